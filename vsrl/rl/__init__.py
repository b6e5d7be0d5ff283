"""Gymnasium environments of the servo (issues 13 and 24), registered on import.

    import gymnasium, vsrl.rl
    env = gymnasium.make("vsrl/ServoTable1-v0")          # a ready-made task, no keywords
    env = gymnasium.make("vsrl/Servo-v0", task="tasks/6_1_1_ideal_qlearning.toml",
                         observation="grid", action="discrete", reward="eq18", goal="area1")

The ids (docs/environments.md):

* ``vsrl/Servo-v0``: any task file, every keyword of ``vsrl.rl.gym_env.ServoGymEnv``. No
  ``max_episode_steps`` in its spec: the budget is the task's own (``controller.max_iterations``,
  300 to 4000 in tasks/) or the ``max_steps`` keyword, and the environment truncates there
  itself, with a measured last observation; a registry-wide number would cut some tasks short
  or never fire. ``gymnasium.make(..., max_episode_steps=M)`` adds a time limit as usual.
* ``vsrl/ServoTable1-v0``, ``vsrl/ServoTable2-v0``: the UR5 from starts around the paper's Table
  1 / Table 2 pose (tasks/table1_near.toml, tasks/table2_near.toml), exact features with their
  1 px noise; ``vsrl/ServoFreeCamera-v0``: the free camera from CNS-style shell starts
  (tasks/wide.toml). Each: "normalised" observations, "twist" actions, the "dense" reward, goal
  "converge", the arm's safe envelope on (``scene.twist_envelope = "scale"``: slowed, never
  halted, near singularities and joint limits; on the arm, 5 ms physics steps, ``ARM_PHYSICS``)
  and ``max_episode_steps`` in its spec
  (``EPISODE_STEPS``). Keywords change the defaults (``observation="goal", reward="sparse"`` for
  HER); ``overrides`` add to the id's settings. For another budget pass both
  ``max_steps=M`` (the environment's) and ``max_episode_steps=M`` (the time limit).

The observation and action encoders (``vsrl.rl.observation_encoding``, ``vsrl.rl.action_encoding``)
are shared with the policy controller (``vsrl.rl.policy_controller``) so a trained policy sees and
acts in ``vsrl.run`` as it did here.
"""

ENV_ID = "vsrl/Servo-v0"
TABLE1_ID = "vsrl/ServoTable1-v0"
TABLE2_ID = "vsrl/ServoTable2-v0"
FREE_CAMERA_ID = "vsrl/ServoFreeCamera-v0"

#: The settings every ready-made id applies: the projection of the points (nothing rendered)
#: and the arm's safe envelope.
PRESET_OVERRIDES = ('features.source="exact"', 'scene.twist_envelope="scale"')
#: Steps per episode of the ready-made ids: room for the paper's hybrid (~660 / ~720 iterations
#: from the tables' starts, docs/bench/controllers.md) and IBVS (<= ~930) on the arm; the wide
#: task's own budget (300, IBVS with lambda 0.1) on the free camera.
EPISODE_STEPS = {TABLE1_ID: 1000, TABLE2_ID: 1000, FREE_CAMERA_ID: 300}
TASKS = {TABLE1_ID: "tasks/table1_near.toml", TABLE2_ID: "tasks/table2_near.toml",
         FREE_CAMERA_ID: "tasks/wide.toml"}
#: The arm ids' physics: 5 ms MuJoCo steps (200 a control iteration) instead of the tasks' 50 ms,
#: re-mapping the twist every 0.2 s as the tasks do. At 50 ms steps an arm driven at full joint
#: speed, as random exploration drives it, is not integrated faithfully: joint speeds reach
#: ~18 rad/s against a pi rad/s command and the joints pass their limits by ~15 deg; at 5 ms
#: they stay within ~3.7 rad/s and inside the limits (docs/bench/random_actions.md).
ARM_PHYSICS = ("scene.physics_substeps=200", "scene.remap_substeps=40")
#: Extra settings per id (the wide task is already the free camera; said again so the id means
#: the free camera whatever the file becomes).
EXTRA_OVERRIDES = {TABLE1_ID: ('scene.plant="arm"', *ARM_PHYSICS),
                   TABLE2_ID: ('scene.plant="arm"', *ARM_PHYSICS),
                   FREE_CAMERA_ID: ('scene.plant="free"',)}
DEFAULTS = {"observation": "normalised", "action": "twist", "reward": "dense", "goal": "converge"}


def preset_kwargs(env_id: str) -> dict:
    """The keywords a ready-made id passes to ``ServoGymEnv`` (``gymnasium.make`` merges the
    caller's over them)."""
    return {"task": TASKS[env_id], "preset_overrides": (*PRESET_OVERRIDES, *EXTRA_OVERRIDES[env_id]),
            "max_steps": EPISODE_STEPS[env_id], **DEFAULTS}


try:
    from gymnasium.envs.registration import register, registry
except ModuleNotFoundError as missing:  # `make run` installs the core only: the ids need `rl`
    if missing.name != "gymnasium":
        raise
else:
    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="vsrl.rl.gym_env:ServoGymEnv")
    for _id in TASKS:
        if _id not in registry:
            register(id=_id, entry_point="vsrl.rl.gym_env:ServoGymEnv",
                     max_episode_steps=EPISODE_STEPS[_id], kwargs=preset_kwargs(_id))

__all__ = ["ARM_PHYSICS", "ENV_ID", "FREE_CAMERA_ID", "TABLE1_ID", "TABLE2_ID", "EPISODE_STEPS",
           "preset_kwargs"]
