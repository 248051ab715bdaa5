"""bench/sweep_aversion.py: the epistemic trial's planner view, the refusal of two worlds, and
pairs disjoint from the study's."""
import numpy as np
import pytest
import torch

from bench import sweep_aversion
from push_models.base import scalar_uncertainty
from push_models.field import FieldPushModel, UncertaintyBlob
from push_planner.runs import aversion


def test_epistemic_dynamics_weighs_only_the_lack_of_data():
    # the field's epistemic part is its blob, the aleatoric part its base sigma: far from the
    # blob the planner's sigma-hat is ~0 (the total keeps base_sigma), at it the blob's share
    model = FieldPushModel(base_sigma=0.004, blobs=[UncertaintyBlob((0.0, 0.0), 0.05, 0.02)])
    dyn = sweep_aversion.epistemic_dynamics(model)
    states = torch.tensor([[0.0, 0.0, 0.0], [0.4, 0.4, 0.0]], dtype=torch.float64)
    actions = torch.tensor([[0.5, 0.0, 0.02]] * 2, dtype=torch.float64)
    mean, unc = dyn(states, actions)
    p = model.predict(states, actions)
    assert torch.allclose(mean, p.mean)
    assert torch.allclose(unc, scalar_uncertainty(p.sigma_epistemic, model.angle_length_scale))
    assert unc[1] < 1e-6 < 0.004 < float(p.uncertainty[1])
    assert float(unc[0]) > 0.01 and float(unc[0]) < float(p.uncertainty[0])


def test_hazard_and_unseen_together_are_refused(tmp_path):
    with pytest.raises(SystemExit, match="two worlds"):
        sweep_aversion.main(["--model", str(tmp_path / "m.pt"), "--hazard", "--unseen"])


def test_the_mapped_and_unmapped_hazard_worlds_together_are_refused(tmp_path):
    with pytest.raises(SystemExit, match="two worlds"):
        sweep_aversion.main(["--model", str(tmp_path / "m.pt"), "--hazard",
                             "--hazard-unmapped"])
    with pytest.raises(SystemExit, match="two worlds"):
        sweep_aversion.main(["--model", str(tmp_path / "m.pt"), "--hazard-unmapped",
                             "--unseen"])


def test_a_temperature_that_is_not_positive_is_refused_before_any_work(tmp_path):
    # the model file does not exist: the refusal comes before it is read
    with pytest.raises(SystemExit, match="--temperatures must be > 0"):
        sweep_aversion.main(["--model", str(tmp_path / "m.pt"), "--temperatures", "10", "0"])


def test_place_dynamics_weighs_the_place_fields_variance_alone(tmp_path):
    # a hybrid whose place field is large at one cell and zero elsewhere: the planner's
    # sigma-hat is the field's there and ~0 away from it, while the model's total keeps the
    # network's variance everywhere; a model without a field is refused
    import numpy as np

    from push_models.hybrid import HybridModel
    from push_models.place_field import PlaceField
    model = HybridModel()
    with pytest.raises(ValueError, match="place field"):
        sweep_aversion.place_dynamics(model)
    values = np.zeros((3, 9, 9))
    values[:, 4, 4] = [1e-4, 1e-4, 1e-2]
    model.set_place_field(PlaceField(origin=(-0.4, -0.4), cell=0.1, values=values,
                                     bandwidth=0.05))
    dyn = sweep_aversion.place_dynamics(model)
    states = torch.tensor([[0.0, 0.0, 0.0], [0.4, 0.4, 0.0]], dtype=torch.float64)
    actions = torch.tensor([[0.5, 0.0, 0.02]] * 2, dtype=torch.float64)
    mean, unc = dyn(states, actions)
    lean_mean, total = model.predict_mean_uncertainty(states, actions)
    assert torch.allclose(mean, lean_mean)
    assert float(unc[1]) < 1e-6 < float(total[1])
    assert float(unc[0]) > 0.005


def test_the_sweeps_pairs_are_disjoint_from_the_studys():
    study = [sg for seed in sweep_aversion.STUDY_SEEDS
             for sg in aversion.crossing_pairs(sweep_aversion.STUDY_PAIRS_CHECKED, seed)]
    # a study of 20 pairs (or of any number up to the checked 100) draws the same first pairs
    for got, first in zip(aversion.crossing_pairs(20, 1), study[100:120]):
        np.testing.assert_array_equal(got[0], first[0])
        np.testing.assert_array_equal(got[1], first[1])
    sweep = aversion.crossing_pairs(30, 100)          # the recorded sweeps' pairs
    assert aversion.nearest_pair(sweep, study) > sweep_aversion.SAME_PAIR
    assert aversion.nearest_pair(study[:5], study) == 0.0
    start, goal = study[7]
    moved = [(start + [0.0005, 0, 0], goal - [0, 0.0005, 0])]
    assert aversion.nearest_pair(moved, study) == pytest.approx(0.0005)


def test_a_sweep_on_a_study_seeds_pairs_is_refused_before_any_work(tmp_path):
    # the model file does not exist: the refusal comes before it is read
    with pytest.raises(SystemExit, match="a sweep pair is a study pair"):
        sweep_aversion.main(["--model", str(tmp_path / "m.pt"), "--pair-seed", "2",
                             "--pairs", "3"])


def test_the_alg2_sweeps_rule_takes_success_then_boxes_then_pushes():
    from bench import sweep_alg2

    def row(successes, lost, pushes):
        return {"summary": {"successes": successes, "lost": lost,
                            "pushes_to_success_mean": pushes}}
    rows = [row(18, 0, 15.0), row(19, 1, 20.0), row(19, 0, 22.0), row(19, 0, 21.0),
            row(0, 0, None)]
    assert sweep_alg2.choose(rows) == 3
    assert sweep_alg2.choose([row(0, 2, None), row(0, 1, None)]) == 1
    # in the unseen world the pushes into the region come before the pushes to success
    rows = [row(20, 0, 16.0), row(20, 0, 20.0), row(19, 0, 14.0)]
    for r, into in zip(rows, (9.7, 2.1, 0.5)):
        r["summary"]["pushes_in_unseen_per_run"] = into
    assert sweep_alg2.choose(rows) == 0 and sweep_alg2.choose(rows, unseen=True) == 1


@pytest.mark.parametrize("args, words", [
    (["--patiences", "0"], "--patiences must be >= 1"),
    (["--lookaheads", "-0.1"], "--lookaheads must be >= 0"),
    (["--study-world", "moon"], "unknown --study-world 'moon'"),
    (["--params", "no_such_planner"], "no config/no_such_planner.yaml"),
    (["--pair-seed", "0", "--pairs", "2"], "a sweep pair is a study pair"),
    (["--workers", "0"], "--workers must be a whole number"),
    ([], "no such file"),
])
def test_the_alg2_sweep_refuses_bad_settings_before_any_work(tmp_path, args, words):
    from bench import sweep_alg2
    with pytest.raises(SystemExit, match=words):
        sweep_alg2.main(["--model", str(tmp_path / "m.pt"), "--out", str(tmp_path / "o"),
                         *args])
    assert not (tmp_path / "o").exists()
