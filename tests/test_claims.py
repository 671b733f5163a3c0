"""rgbdvs.analysis.claims: verdicts on constructed results whose answers are known."""

from pathlib import Path

import pandas as pd
import pytest

from rgbdvs.analysis.claims import check_claims, class_iou, night_gap
from rgbdvs.runs import Results

CLASSES = ["pole", "road", "road_line", "sidewalk", "pedestrian", "vehicle"]


def _results(*, tm, fps, seed_std=0.0, night_tm=None, pole=(0.2, 0.3), seeds=(0, 1)):
    """tm/fps: model → value, the same on both test sets; night_tm: model → night TM."""
    rows = [dict(dataset=d, model=m, n_seeds=len(seeds) if m != "W-Net" else 1, tm=tm[m],
                 tm_seed_std=seed_std if m != "W-Net" else None, fps=fps[m], paper_tm=0.2)
            for d in ("test_A", "test_B") for m in ("A0", "A1", "W-Net")]
    evals = {}
    for s in "AB":
        for m in ("A0", "A1", "W-Net"):
            for seed in (seeds if m != "W-Net" else (0,)):
                night = (night_tm or tm)[m]
                evals[f"{s}_{m}_seed{seed}_per_sample"] = pd.DataFrame(
                    {"time_of_day": ["night", "noon", "noon"], "tm": [night, tm[m], tm[m]]})
                iou = {"A0": pole[0], "A1": pole[1]}.get(m, 0.1)
                evals[f"{s}_{m}_seed{seed}_per_class"] = pd.DataFrame(
                    {"class": CLASSES, "iou_pooled": [iou, 0.9, 0.5, 0.6, 0.3, iou]})
    return Results(scale="test", path=Path("."), table1=pd.DataFrame(rows), test_results=None,
                   logs={}, eval=evals)


def _verdicts(results):
    claims = check_claims(results)
    return {row.claim.rsplit(" (", 1)[0]: row.verdict for row in claims.itertuples() if "test_A" in row.claim}


def test_all_claims_hold_on_results_built_to_satisfy_them():
    results = _results(tm={"A0": 0.30, "A1": 0.25, "W-Net": 0.27}, fps={"A0": 100, "A1": 80, "W-Net": 50},
                       night_tm={"A0": 0.50, "A1": 0.30, "W-Net": 0.4})
    assert set(_verdicts(results).values()) == {"held"}
    assert len(check_claims(results)) == 12  # 6 claims × 2 test sets


def test_claims_fail_when_the_numbers_say_so():
    results = _results(tm={"A0": 0.25, "A1": 0.30, "W-Net": 0.50}, fps={"A0": 70, "A1": 80, "W-Net": 90},
                       pole=(0.3, 0.2))
    verdicts = _verdicts(results)
    assert verdicts["A1 has a lower TM than A0"] == "did not hold"
    assert verdicts["A0 is faster than A1"] == "did not hold"
    assert verdicts["one A1 is faster than four W-Nets"] == "did not hold"
    assert verdicts["A1 and W-Net are comparable in TM"] == "did not hold"  # |0.30 - 0.50| > 0.035
    assert verdicts["A1 segments poles and vehicles better than A0"] == "did not hold"
    assert verdicts["A1's advantage over A0 is larger at night"] == "did not hold"


def test_classes_no_model_segments_make_the_thin_object_claim_untestable():
    results = _results(tm={"A0": 0.30, "A1": 0.25, "W-Net": 0.27}, fps={"A0": 1, "A1": 1, "W-Net": 1},
                       pole=(0.0, 0.001))
    assert _verdicts(results)["A1 segments poles and vehicles better than A0"].startswith("not testable")


def test_a_gap_smaller_than_the_seed_spread_is_flagged():
    results = _results(tm={"A0": 0.30, "A1": 0.29, "W-Net": 0.29}, fps={"A0": 1, "A1": 1, "W-Net": 1},
                       seed_std=0.02)
    assert _verdicts(results)["A1 has a lower TM than A0"] == "held, within seed spread"


def test_night_gap_and_class_iou_values():
    results = _results(tm={"A0": 0.30, "A1": 0.25, "W-Net": 0.27}, fps={"A0": 1, "A1": 1, "W-Net": 1},
                       night_tm={"A0": 0.50, "A1": 0.30, "W-Net": 0.4})
    gaps = night_gap(results, "A")
    assert gaps["night"] == pytest.approx(0.20) and gaps["day"] == pytest.approx(0.05)
    assert class_iou(results, "B", "A1")["pole"] == pytest.approx(0.3)
