"""Devices: a CUDA request falls back to the CPU where there is no GPU, and says so; the E-MDN
moves every tensor it computes with; a CPU-only model stays on the CPU.

"meta" stands in for a second device here: an op that mixes a meta tensor with a CPU tensor
raises, as one mixing a GPU tensor with a CPU tensor does, so a tensor left behind shows."""
import logging

import numpy as np
import pytest
import torch

from push_models.base import check_device_name, place_model, resolve_device
from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.gp import GaussianProcessModel
from push_planner.config import MPPIConfig, MPPINodeSettings
from push_planner.mppi import MPPI, as_dynamics

HAS_GPU = torch.cuda.is_available()
META = torch.device("meta")


def test_cpu_is_the_cpu():
    assert resolve_device("cpu") == (torch.device("cpu"), "")


def test_cuda_without_a_gpu_falls_back_to_the_cpu_and_says_so():
    device, note = resolve_device("cuda")
    if HAS_GPU:
        assert device.type == "cuda" and note == ""
    else:
        assert device == torch.device("cpu")
        assert "no GPU" in note and "running on the CPU" in note


def test_a_gpu_index_that_is_not_there_falls_back():
    device, note = resolve_device("cuda:99")
    assert device == torch.device("cpu") and "cuda:99" in note


@pytest.mark.parametrize("bad", ["gpu", "CUDA", "cuda:", "cuda:x", "", "mps", 0])
def test_a_device_name_that_is_none_is_refused(bad):
    with pytest.raises(ValueError, match="device must be"):
        check_device_name(bad)
    with pytest.raises(ValueError, match="device must be"):
        resolve_device(bad)


def test_the_node_setting_takes_cpu_or_cuda_only():
    assert MPPINodeSettings(device="cuda").device == "cuda"
    with pytest.raises(ValueError, match="device"):
        MPPINodeSettings(device="gpu")


def test_mppi_asked_for_cuda_without_a_gpu_plans_as_on_the_cpu(caplog):
    if HAS_GPU:
        pytest.skip("a GPU is present: the fallback does not happen here")
    model = EnsembleMDN(EMDNConfig(n_members=3, hidden=(8,)))
    cfg = MPPIConfig(num_samples=40, horizon=3, decay_steps=4, gamma=1.0)
    with caplog.at_level(logging.WARNING, logger="push_planner.mppi"):
        asked = MPPI(model, cfg, device="cuda")
    assert asked.device == torch.device("cpu") and "no GPU" in asked.device_note
    assert any("no GPU" in r.getMessage() for r in caplog.records)
    plain = MPPI(model, cfg, device="cpu")
    assert plain.device_note == ""
    state, goal = [0.6, -0.2, 0.0], [0.7, -0.1, 0.3]
    np.testing.assert_array_equal(asked.step(state, goal), plain.step(state, goal))


def test_the_emdn_moves_every_tensor_it_computes_with():
    model = EnsembleMDN(EMDNConfig(n_members=4, hidden=(8, 8), n_mixtures=2))
    model.set_calibration([1.5, 2.0, 0.5])
    rows = torch.tensor([[0.6, -0.2, 0.1]]).repeat(5, 1)
    acts = torch.tensor([[1.0, 0.0, 0.5]]).repeat(5, 1)
    assert model.to(META) is model and model.device == META
    left = [k for k, v in vars(model).items()
            if isinstance(v, torch.Tensor) and v.device != META and k != "calibration"]
    assert not left, f"tensors left on the CPU: {left}"
    # Inputs on any device are taken to the model's; every op runs there (meta: shapes only).
    for s, a in ((rows.to(META), acts.to(META)), (rows, acts)):
        mean, unc = model.predict_mean_uncertainty(s, a)
        assert mean.device == META and mean.shape == (5, 3) and unc.shape == (5,)
        p = model.predict(s, a)
        assert p.sigma_epistemic.device == META


def test_a_model_that_runs_on_the_cpu_only_stays_there():
    gp = GaussianProcessModel()
    assert place_model(gp, "cpu") == (torch.device("cpu"), "")
    with pytest.raises(ValueError, match="CPU only"):
        gp.to(META)
    assert gp.device == torch.device("cpu")


def test_as_dynamics_moves_a_model_that_can_move():
    model = EnsembleMDN(EMDNConfig(n_members=2, hidden=(4,)))
    dynamics = as_dynamics(model, META)
    assert model.device == META
    mean, _ = dynamics(torch.zeros(3, 3, device=META), torch.zeros(3, 3, device=META))
    assert mean.device == META
