"""The network: Deep Sets invariance, identity start, chunked application, our Adam."""

import itertools
import os

import pytest
import torch

from sculpt_cli.model import DeepSetsEncoder, InterpolationFlow
from sculpt_cli.model.optim import Adam, RelativeGradClip


def test_deepsets_is_permutation_invariant():
    torch.manual_seed(0)
    enc = DeepSetsEncoder(hidden=16, code_dim=8).double()
    x = torch.randn(40, 3, dtype=torch.float64)
    perm = torch.randperm(40)
    assert torch.allclose(enc(x), enc(x[perm]), atol=1e-12)
    assert not torch.allclose(enc(x), enc(x * 2.0))  # but it does see the shape


def test_untrained_flow_is_identity_and_trajectory_has_t_steps():
    torch.manual_seed(0)
    flow = InterpolationFlow(steps=5, code_dim=8, hidden=16)
    x = torch.randn(100, 3)
    code = flow.encode(torch.randn(50, 3))
    traj = flow.trajectory(x, code)
    assert len(traj) == 5
    for p in traj:
        assert torch.equal(p, x)


def test_apply_chunked_equals_trajectory():
    torch.manual_seed(1)
    flow = InterpolationFlow(steps=3, code_dim=8, hidden=16)
    for p in flow.parameters():  # move away from the identity start
        p.data.normal_(0, 0.3)
    x = torch.randn(1000, 3)
    code = flow.encode(torch.randn(50, 3))
    full = torch.stack(flow.trajectory(x, code))
    chunked = flow.apply_chunked(x, code, chunk=97)
    assert torch.allclose(full, chunked, atol=1e-6)


@pytest.mark.parametrize("scale", [1.0, 10.0])
def test_step_mlp_split_layer_equals_mlp_on_concatenation(scale):
    """The folded code bias and the scaled weights are the plain MLP on ``[s p, z]``, in
    value and in gradient (float64 gradcheck on points, code and weights)."""
    torch.manual_seed(2)
    flow = InterpolationFlow(steps=1, code_dim=4, hidden=8, input_scale=scale).double()
    step = flow.step_nets[0]
    for p in step.parameters():
        p.data.normal_()
    x, z = torch.randn(20, 3, dtype=torch.float64), torch.randn(4, dtype=torch.float64)

    def reference(x, z):
        w = torch.cat([step.point_in.weight, step.code_in.weight], dim=1)
        h = torch.nn.functional.silu(torch.cat([x * scale, z.expand(len(x), 4)], 1) @ w.T + step.point_in.bias)
        return step.body(h)

    assert torch.allclose(step(x, z), reference(x, z), atol=1e-12)
    x.requires_grad_(True)
    z.requires_grad_(True)
    assert torch.autograd.gradcheck(step, (x, z))
    out = step(x, z).pow(2).sum()
    grads = torch.autograd.grad(out, list(step.parameters()))
    ref_grads = torch.autograd.grad(reference(x, z).pow(2).sum(), list(step.parameters()))
    assert all(torch.allclose(g, r, atol=1e-10) for g, r in zip(grads, ref_grads))


@pytest.mark.parametrize("flat", [False, True])
def test_adam_matches_torch_optim_adam(flat):
    torch.manual_seed(3)
    a, b = torch.nn.Linear(5, 4), torch.nn.Linear(5, 4)
    b.load_state_dict(a.state_dict())
    ours, ref = Adam(a.parameters(), lr=1e-2, flat=flat), torch.optim.Adam(b.parameters(), lr=1e-2)
    x = torch.randn(16, 5)
    for i in range(30):
        for net, opt in ((a, ours), (b, ref)):
            opt.zero_grad()
            (net(x).sin() ** 2).sum().backward()
            opt.step()
        if i == 15:
            ours.lr *= 0.5
            for g in ref.param_groups:
                g["lr"] *= 0.5
    assert torch.allclose(a.weight, b.weight, atol=1e-6)
    assert torch.allclose(a.bias, b.bias, atol=1e-6)


def test_relative_clip_scales_only_a_spike_to_its_bound():
    """The first gradient starts the average; one under ``ratio`` times it is left bit for bit;
    a spike is scaled to exactly the bound (same direction, one norm over every tensor), and
    the average then takes the clipped norm."""
    torch.manual_seed(0)
    clip = RelativeGradClip(5.0, decay=0.9)
    g = [torch.randn(7, 3), torch.randn(4)]
    norm = float(torch.sqrt(sum(t.pow(2).sum() for t in g)))
    first = [t.clone() for t in g]
    clip(g)
    assert all(torch.equal(a, b) for a, b in zip(g, first)) and clip.clipped == 0
    assert float(clip.average) == pytest.approx(norm, rel=1e-6)
    calm = [t * 3.0 for t in first]  # 3x the average: under the bound
    kept = [t.clone() for t in calm]
    clip(calm)
    assert all(torch.equal(a, b) for a, b in zip(calm, kept)) and clip.clipped == 0
    average = 0.9 * norm + 0.1 * 3.0 * norm
    assert float(clip.average) == pytest.approx(average, rel=1e-6)
    spike = [t * 100.0 for t in first]
    clip(spike)
    assert clip.clipped == 1
    clipped_norm = float(torch.sqrt(sum(t.pow(2).sum() for t in spike)))
    assert clipped_norm == pytest.approx(5.0 * average, rel=1e-5)
    assert all(torch.allclose(a / clipped_norm, b / norm, atol=1e-6) for a, b in zip(spike, first))
    after = 0.9 * average + 0.1 * 5.0 * average
    assert float(clip.average) == pytest.approx(after, rel=1e-5)
    state = clip.state()
    clip([t * 100.0 for t in first])
    assert clip.clipped == 2
    clip.set_state(state)  # as it was before that call
    assert clip.clipped == 1 and float(clip.average) == pytest.approx(after, rel=1e-5)


def test_relative_clip_off_zero_and_nan_gradients():
    off = RelativeGradClip(0.0)
    g = [torch.ones(3)]
    off(g), off([torch.full((3,), 1e6)])
    assert off.average is None and off.clipped == 0
    clip = RelativeGradClip(2.0)
    clip([torch.zeros(3)])  # an average of 0 bounds nothing: the next gradient starts afresh
    big = torch.full((3,), 7.0)
    clip([big])
    assert torch.equal(big, torch.full((3,), 7.0)) and clip.clipped == 0
    assert float(clip.average) == pytest.approx(float(big.norm()))
    bad = torch.tensor([float("nan"), 1.0, 1.0])
    clip([bad])  # a broken gradient is left to show itself, not hidden by a scale
    assert torch.isnan(bad[0]) and bad[1] == 1.0 and clip.clipped == 0


def test_every_config_field_has_a_docstring():
    from dataclasses import fields

    from sculpt_cli.config import BlendConfig, ExportConfig, FitConfig, field_docs
    from sculpt_cli.pipeline.train import TrainConfig

    for cls in (FitConfig, ExportConfig, BlendConfig, TrainConfig):
        docs = field_docs(cls)
        missing = [f.name for f in fields(cls) if not docs.get(f.name)]
        assert not missing, (cls.__name__, missing)


def test_source_conditioned_flow_sees_both_codes_and_needs_the_source():
    torch.manual_seed(4)
    flow = InterpolationFlow(steps=2, code_dim=8, hidden=16, encode_source=True)
    target, source = torch.randn(50, 3), torch.randn(60, 3)
    code = flow.encode(target, source)
    assert code.shape == (16,)
    assert torch.equal(code[:8], flow.encoder(target)) and torch.equal(code[8:], flow.encoder(source))
    assert torch.allclose(flow.encode(target, source[torch.randperm(60)]), code, atol=1e-6)
    for p in flow.parameters():
        p.data.normal_(0, 0.3)
    x = torch.randn(30, 3)
    other = flow.encode(target, source * 2.0)
    assert not torch.allclose(flow(x, flow.encode(target, source)), flow(x, other))  # the source matters
    with pytest.raises(ValueError, match="source"):
        flow.encode(target)


def test_encoder_input_scale_is_the_same_encoder_on_scaled_points():
    torch.manual_seed(5)
    scaled = DeepSetsEncoder(hidden=16, code_dim=8, input_scale=10.0).double()
    plain = DeepSetsEncoder(hidden=16, code_dim=8).double()
    plain.load_state_dict(scaled.state_dict())
    x = torch.randn(40, 3, dtype=torch.float64)
    assert torch.allclose(scaled(x), plain(10.0 * x), atol=1e-12)
    deep = DeepSetsEncoder(hidden=16, code_dim=8, layers=3)
    assert sum(isinstance(m, torch.nn.Linear) for m in deep.phi) == 3


def test_default_encoder_keeps_the_shipped_checkpoint_s_architecture():
    from pathlib import Path

    from sculpt_cli.model.checkpoint import load_checkpoint
    from sculpt_cli.pipeline.fit import build_model
    from sculpt_cli.pipeline.train import TrainConfig

    ck = load_checkpoint(Path(__file__).resolve().parents[1] / "models" / "default.pt")
    flow = build_model(TrainConfig.from_dict(ck["config"]).fit)
    flow.load_state_dict(ck["model"])  # strict: every tensor name and shape matches


def test_step_factors_rise_geometrically_from_first_to_last():
    from sculpt_cli.model.flow import step_scales

    flow = InterpolationFlow(steps=8, code_dim=4, hidden=8, input_scale=10.0, input_scale_last=20.0)
    scales = [h.input_scale for h in flow.step_nets]
    assert scales[0] == pytest.approx(10.0) and scales[-1] == pytest.approx(20.0)
    ratios = [b / a for a, b in itertools.pairwise(scales)]
    assert ratios == pytest.approx([2 ** (1 / 7)] * 7)
    assert step_scales(10.0, 0.0, 8) == [10.0] * 8  # 0: one factor for every step
    assert step_scales(10.0, 20.0, 1) == [10.0]


def test_checkpoint_configs_from_before_rising_factors_keep_one_factor():
    # a checkpoint's config written before the field existed builds the network it was trained as
    from dataclasses import asdict

    from sculpt_cli.config import FitConfig
    from sculpt_cli.pipeline.fit import build_model
    from sculpt_cli.pipeline.train import TrainConfig

    old = asdict(TrainConfig())
    del old["fit"]["input_scale_last"], old["fit"]["frame_area_share"]
    fit = TrainConfig.from_dict(old).fit
    assert fit.input_scale_last == 0.0
    assert fit.frame_area_share == 0.0  # nor did they draw on the last step's surface
    assert {h.input_scale for h in build_model(fit).step_nets} == {fit.input_scale}
    assert FitConfig().input_scale_last > FitConfig().input_scale  # per-pair fits do rise


@pytest.mark.parametrize("field,value", [("frame_area_share", 1.5), ("frame_area_share", -0.1),
                                         ("frame_area_every", 0), ("frame_area_start", -1)])
def test_frame_area_settings_out_of_range_are_refused(field, value):
    from sculpt_cli.config import FitConfig
    from sculpt_cli.errors import UsageError

    with pytest.raises(UsageError, match=field):
        FitConfig(**{field: value}).validate()


def test_a_cuda_fit_runs_with_deterministic_kernels_and_a_cpu_fit_as_it_was(monkeypatch):
    """The same seed must give the same files on a GPU too: within a CUDA fit torch's
    deterministic algorithms are on (warning, not failing, on an operation without one) and
    cuBLAS has its fixed workspace; both are put back afterwards, and a CPU fit changes
    neither (its kernels are deterministic already). A `torch.device("cuda")` is only a
    name, so this runs without a GPU."""
    from sculpt_cli.pipeline.device import reproducible_on

    monkeypatch.setenv("CUBLAS_WORKSPACE_CONFIG", "")  # so the variable's absence is what teardown restores
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG")
    assert not torch.are_deterministic_algorithms_enabled()
    with reproducible_on(torch.device("cpu")):
        assert not torch.are_deterministic_algorithms_enabled()
    assert "CUBLAS_WORKSPACE_CONFIG" not in os.environ
    with reproducible_on(torch.device("cuda", 0)):
        assert torch.are_deterministic_algorithms_enabled()
        assert torch.is_deterministic_algorithms_warn_only_enabled()
        assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":4096:8"
    assert not torch.are_deterministic_algorithms_enabled()
    monkeypatch.setenv("CUBLAS_WORKSPACE_CONFIG", ":16:8")  # a user's own setting is kept
    with pytest.raises(KeyError):
        with reproducible_on(torch.device("cuda")):
            raise KeyError("inside")
    assert not torch.are_deterministic_algorithms_enabled() and os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":16:8"
