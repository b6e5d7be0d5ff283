"""Benchmarks: `python -m vsrl.bench loop` (cost of one control iteration, by stage) and
`python -m vsrl.bench learning` (cost of one database update plus one training pass).

Benchmarks print medians and ratios measured in the same process and run; tests never
assert on timings (the machine is shared).
"""
