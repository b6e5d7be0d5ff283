"""Benchmarks: `python -m vsrl.bench loop` (cost of one control iteration, by stage),
`learning` (one database update plus one training pass), `timebase` (the paper's clock against
0.04 s, and how well the arm tracks the commanded twist) and `micro` (recorder frame, trajectory
row and blob detection costs, the figures tests used to time).

Benchmarks print medians and ratios measured in the same process and run; tests never
assert on timings (the machine is shared).
"""
