"""Benchmarks: `python -m vsrl.bench NAME [options]`, one per entry of :data:`BENCHMARKS` (the
one table `vsrl bench --help` and `vsrl --help` list them from): e.g. `loop` (cost of one
control iteration, by stage), `learning` (one database update plus one training pass),
`timebase` (the paper's clock against 0.04 s, and how well the arm tracks the commanded twist)
and `micro` (recorder frame, trajectory row and blob detection costs, the figures tests used to
time).

Benchmarks print medians and ratios measured in the same process and run; tests never
assert on timings (the machine is shared).
"""

#: name -> (module whose main(argv) parses its own options, or None: the options are parsed
#: in vsrl.bench.__main__; one line for --help). Kept free of imports, so listing is cheap.
BENCHMARKS: dict[str, tuple[str | None, str]] = {
    "loop": (None, "cost of one control iteration by stage, against one physics step + render"),
    "learning": (None, "one database update plus one training pass of the Q-network"),
    "timebase": (None, "iteration cost and twist tracking per clock"),
    "gym": (None, "Gymnasium env.step against a vsrl.run iteration"),
    "micro": (None, "recorder frame, trajectory append, blob detection"),
    "controllers": ("vsrl.experiments.controller_bench",
                    "every controller kind over the same starts and disturbances (= vsrl report controllers)"),
    "render": ("vsrl.bench.render", "what the wrist-camera render costs against the scene's limit"),
    "peers": ("vsrl.bench.peers", "the IBVS loop against machinevision-toolbox-python's, and the arm's rate"),
    "random-actions": ("vsrl.bench.random_actions",
                       "random exploration on the arm: halting twist mapping and the safe envelope"),
    "vector": ("vsrl.bench.vector", "the batched free-camera environment's speed, and an IBVS success map"),
    "ros": ("vsrl.bench.ros_loop", "what ROS 2 adds to one control iteration"),
}
