"""The real-fabric report's rms-against-floor table: ratios from the fit's own numbers, and a verdict on the
rms goal that follows the measured floor (not a fixed sentence)."""

from sim.fitting.report import GOALS, rms_against_floor


def _fit(best, seed_mean, floor_best, floor_pair):
    return {"quality": {"rms_radial_mm": best, "rms_radial_mm_seed_mean": seed_mean,
                        "rms_floor": {"best_of_k_mm": floor_best, "pair_mm": floor_pair, "k_best": 4}}}


def _row(text, name):
    return next(line for line in text.splitlines() if line.startswith(f"| {name} "))


def test_ratios_are_the_simulated_over_the_real_figures():
    text = rms_against_floor({"a": _fit(8.0, 9.0, 6.4, 7.5)})
    cells = [c.strip() for c in _row(text, "a").split("|")[1:-1]]
    assert cells[3] == f"{8.0 / 6.4:.2f}" and cells[6] == f"{9.0 / 7.5:.2f}"
    assert cells[7].startswith("yes")
    assert "for every fabric" in text


def test_verdict_counts_fabrics_whose_floor_is_below_the_goal():
    low = GOALS["rms_mm"] * 0.5  # a fabric whose real re-drapes agree better than the goal
    text = rms_against_floor({"a": _fit(8.0, 9.0, 6.4, 7.5), "b": _fit(2.0, 2.2, low * 0.9, low)})
    assert _row(text, "b").rstrip(" |").split("|")[-1].strip().startswith("NO")
    assert "for 1 of 2 fabrics" in text
    assert f"b's, {low:.1f} mm" in text  # the lowest floor is named with its value


def test_a_fit_without_a_floor_is_marked_not_available():
    fit = {"quality": {"rms_radial_mm": 5.0, "rms_radial_mm_seed_mean": 5.5}}
    text = rms_against_floor({"c": fit})
    assert "n/a" in _row(text, "c")
