"""Task regression: every scenario in tasks/ runs headless to its documented outcome
(issue 5 point 8, issue 11 point 4). These are the long runs of the suite (about 10-40 s
each on 2 cores)."""

from pathlib import Path

import numpy as np
import pytest

from servo_helpers import run_config

TASKS = Path(__file__).resolve().parents[1] / "tasks"

# scenario: (documented iterations of seed 0, all points must stay visible, first iteration
# of step 2 or None). docs/design.md ("Results per task") lists these outcomes (paper's 1 s clock unless the name
# ends in _realtime); the test allows 10 % more iterations and 5 more of step 1, so a change
# that slows a task by more than that fails here.
EXPECTED = {
    "6_1_1_ideal_qlearning": (664, True, 20),
    "6_1_1_ideal_qlearning_realtime": (664, True, 20),
    "6_1_1_ideal_sarsa": (665, True, 18),
    "6_1_2_noise_qlearning": (351, True, 20),
    "6_1_2_noise_sarsa": (358, True, 19),
    "6_2_1_calibration": (760, False, 15),  # Table 2: fewer than 3 points visible at the start
    "6_2_2_modeling": (662, False, 15),
    "6_3_hybrid": (917, True, 21),
    "6_3_hybrid_realtime": (1065, True, 21),
    "6_3_ibvs": (1106, True, None),
    "6_3_ibvs_realtime": (1106, True, None),
    "6_3_pbvs": (1161, True, None),  # PBVS (not in the paper) under the 6.3 disturbances
    "7_1_experiment1": (172, True, 8),
    "7_2_experiment2": (330, False, 43),  # one blob visible at the start
    # Start distributions (docs/starts.md): the start drawn from seed 0.
    "table1_near": (494, True, 25),
    "table2_near": (535, False, 14),  # Table 2's side: some points start out of view
    "wide": (53, True, None),  # IBVS on the free camera, lam 0.1
    # The AprilTag target (docs/tag.md): corners found in the render.
    "tag_table1": (117, True, None),  # IBVS, lam 0.05
    "tag_table2": (298, False, 15),  # the hybrid, lam 0.02; two of the tag's corners in view at the start
}
MARGIN = 1.10


def controller_of(name: str) -> str:
    import tomllib

    return tomllib.loads((TASKS / f"{name}.toml").read_text()).get("controller", {}).get("kind", "hybrid")


def test_every_task_has_a_documented_outcome():
    assert {p.stem for p in TASKS.glob("*.toml")} == set(EXPECTED)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_scenario_reaches_its_documented_outcome(name):
    documented, keep_visible, step1_end = EXPECTED[name]
    budget = int(documented * MARGIN)
    result, arrays, dp, dr = run_config((TASKS / f"{name}.toml").read_text(), max_iterations=budget)
    lost = int(np.count_nonzero(~np.all(arrays["visible"], axis=1)))
    print(f"{name}: {result.status} in {result.iterations} iterations, lost-feature iterations "
          f"{lost}, RL active {arrays['delta'].mean():.2f}, pose error {dp * 1000:.1f} mm / {dr:.2f} deg")
    assert result.status == "converged"
    if keep_visible:
        assert lost == 0
    if controller_of(name) == "hybrid":
        delta, step = arrays["delta"], arrays["step"]
        assert delta[0] == 1, "NN-RL drives step 1"
        # On the paper's clock one action moves the feature half a cell per iteration, so
        # step 1 is short (it took ~450 iterations at 1 deg/s on a 0.04 s period).
        step2_from = int(np.argmax(step == 2)) + 1  # iteration numbers start at 1
        assert step2_from <= step1_end + 5, step2_from
        assert np.any(step == 2) and np.any(delta == 0), "step 2 hands over to IBVS"
        if name.startswith("6_1_1"):
            # Section 6.1.1: the small second area keeps NN-RL active as step 2 begins.
            assert delta[np.argmax(step == 2)] == 1


def test_ibvs_alone_cannot_start_from_table2():
    """Fewer than three points visible: IBVS refuses to move (the reason the hybrid exists),
    and the run ends no_command after the lost-target budget rather than at the limit."""
    result, arrays, _, _ = run_config((TASKS / "6_2_2_modeling.toml").read_text(),
                                      overrides=['controller.kind="ibvs"',
                                                 "controller.lost_target_iterations=20"],
                                      max_iterations=60)
    assert result.status == "no_command" and result.iterations == 20
    assert np.all(arrays["visible"].sum(axis=1) < 3)
    assert np.all(arrays["twist"] == 0)
