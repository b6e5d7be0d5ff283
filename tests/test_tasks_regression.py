"""Task regression: every scenario in tasks/ runs headless to its documented outcome
(issue 5 point 8). These are the long runs of the suite (about 20-40 s each on 2 cores)."""

from pathlib import Path

import numpy as np
import pytest

from servo_helpers import run_config

TASKS = Path(__file__).resolve().parents[1] / "tasks"

# scenario: (iteration budget, all points must stay visible). The budget is the documented
# outcome: README "Scenarios" lists the measured iterations of seed 0 for each.
EXPECTED = {
    "6_1_1_ideal_qlearning": (2000, True),
    "6_1_1_ideal_sarsa": (2000, True),
    "6_1_2_noise_qlearning": (2000, True),
    "6_1_2_noise_sarsa": (2000, True),
    "6_2_1_calibration": (2500, False),  # Table 2: fewer than 3 points visible at the start
    "6_2_2_modeling": (2500, False),
    "6_3_hybrid": (2500, True),
    "6_3_ibvs": (2500, True),
    "7_1_experiment1": (2500, True),
    "7_2_experiment2": (2500, False),  # one blob visible at the start
}


def test_every_task_has_a_documented_outcome():
    assert {p.stem for p in TASKS.glob("*.toml")} == set(EXPECTED)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_scenario_reaches_its_documented_outcome(name):
    budget, keep_visible = EXPECTED[name]
    result, arrays, dp, dr = run_config((TASKS / f"{name}.toml").read_text(), max_iterations=budget)
    lost = int(np.count_nonzero(~np.all(arrays["visible"], axis=1)))
    print(f"{name}: {result.status} in {result.iterations} iterations, lost-feature iterations "
          f"{lost}, RL active {arrays['delta'].mean():.2f}, pose error {dp * 1000:.1f} mm / {dr:.2f} deg")
    assert result.status == "converged"
    if keep_visible:
        assert lost == 0
    if "ibvs" not in name:
        delta, step = arrays["delta"], arrays["step"]
        assert delta[0] == 1, "NN-RL drives step 1"
        assert np.any(step == 2) and np.any(delta == 0), "step 2 hands over to IBVS"
        if name.startswith("6_1_1"):
            # Section 6.1.1: the small second area keeps NN-RL active as step 2 begins.
            assert delta[np.argmax(step == 2)] == 1


def test_ibvs_alone_cannot_start_from_table2():
    """Fewer than three points visible: IBVS refuses to move (the reason the hybrid exists)."""
    result, arrays, _, _ = run_config((TASKS / "6_2_2_modeling.toml").read_text(),
                                      overrides=['controller.kind="ibvs"'], max_iterations=20)
    assert result.status == "max_iterations"
    assert np.all(arrays["visible"].sum(axis=1) < 3)
    assert np.all(arrays["twist"] == 0)
