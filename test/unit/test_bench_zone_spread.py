"""bench/bench_zone_spread.py: its table's zone-against-plain ratios and its refusals."""
import math

import pytest

from bench import bench_zone_spread as bzs


def _rows():
    rows = []
    for label, x, y in bzs.PLACES:
        for s, alpha in bzs.PUSHES:
            for length in bzs.LENGTHS:
                zone = label == bzs.PLACES[0][0]
                rows.append({"place": label, "x": x, "y": y, "s": s, "alpha": alpha,
                             "length": length, "moved": 0.8 * length, "world_sd": [0, 0, 0.01],
                             "world_spread": (0.16 * length if zone else 0.001),
                             "sigma_hat": 0.009 if zone else 0.006, "place_part": math.nan})
    return rows


def test_markdown_says_how_the_world_and_the_model_see_the_zone():
    out = {"model": "m.pt", "repeats": 3, "world_seed": 3, "rows": _rows(),
           "random": {"pushes": 4, "rms_position": 0.003, "rms_yaw": 0.05,
                      "mean_sigma": [0.002, 0.002, 0.04]}}
    md = bzs.markdown(out)
    # per length the world's ratio grows with it (0.16 L / 1 mm), the model's stays 1.5x
    assert "1 cm: the world 1.6x, sigma-hat 1.50x" in md
    assert "7 cm: the world 11.2x, sigma-hat 1.50x" in md
    assert "RMS position error 3.00 mm, yaw 2.86 deg" in md
    assert md.count("| in the zone |") == len(bzs.PUSHES) * len(bzs.LENGTHS)
    assert "random general pushes, each" not in md
    # the random pushes repeated at every place: the mean spreads and their ratio
    out["random_actions"] = [dict(r, world_spread=0.006 if r["place"] == bzs.PLACES[0][0]
                                  else 0.002) for r in _rows()]
    md = bzs.markdown(out)
    assert "6.00 mm in the zone, 2.00 mm off it (**3.00x**)" in md
    assert "sigma-hat 9.00 and 6.00 mm (1.50x)" in md


@pytest.mark.parametrize("argv", [["--repeats", "1"], ["--random", "0"],
                                  ["--random-actions", "-1"]])
def test_too_few_repeats_or_pushes_are_refused(argv, tmp_path):
    with pytest.raises(SystemExit, match="--repeats must be"):
        bzs.main(["--model", str(tmp_path / "m.pt"), *argv])
