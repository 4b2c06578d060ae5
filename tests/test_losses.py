"""Each loss against a brute-force reference on tiny inputs: values and gradients."""

import pytest
import numpy as np
import torch

from sculpt_cli.losses import (chamfer_distance, chamfer_distance_bruteforce, neighbourhood_loss, pace_loss,
                               volume_loss)


@pytest.mark.parametrize("form", ["squared", "l1"])
@pytest.mark.parametrize("coverage", [1.0, 2.5])
def test_chamfer_matches_bruteforce_value_and_gradient(form, coverage):
    g = torch.Generator().manual_seed(1)
    pred = torch.randn(17, 3, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.randn(23, 3, generator=g, dtype=torch.float64, requires_grad=True)
    fast = chamfer_distance(pred, target, form=form, coverage_weight=coverage)
    d = (pred[:, None] - target[None]).pow(2).sum(-1)
    red = (lambda x: x.mean()) if form == "squared" else (lambda x: x.sqrt().mean())
    ref = red(d.min(1).values) + coverage * red(d.min(0).values)
    assert torch.allclose(fast, ref, rtol=1e-9, atol=1e-9)
    g_fast = torch.autograd.grad(fast, (pred, target))
    g_ref = torch.autograd.grad(ref, (pred, target))
    for a, b in zip(g_fast, g_ref):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-9)
    if coverage == 1.0:
        assert torch.allclose(fast, chamfer_distance_bruteforce(pred, target, form=form))


@pytest.mark.parametrize("form", ["squared", "l1"])
def test_chamfer_gradcheck(form):
    g = torch.Generator().manual_seed(2)
    pred = torch.randn(9, 3, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.randn(11, 3, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p, t: chamfer_distance(p, t, form=form), (pred, target))


def test_chamfer_is_zero_on_identical_sets_and_uses_prebuilt_tree():
    from scipy.spatial import cKDTree

    x = torch.rand(50, 3, dtype=torch.float64)
    assert float(chamfer_distance(x, x.clone())) == 0.0
    y = x + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)
    tree = cKDTree(y.numpy())
    assert torch.allclose(chamfer_distance(x, y, target_tree=tree), chamfer_distance(x, y))


def _bruteforce_neighbourhood(si, sj, oi, oj):
    num, scale = 0.0, 0.0
    for a, b, c, d in zip(si, sj, oi, oj):
        d0 = float(((a - b) ** 2).sum())
        d1 = float(((c - d) ** 2).sum())
        num += (d0 - d1) ** 2
        scale += d0
    n = len(si)
    return (num / n) / (scale / n) ** 2


def test_neighbourhood_loss_matches_loop_and_gradcheck():
    g = torch.Generator().manual_seed(3)
    si, sj = (torch.randn(7, 3, generator=g, dtype=torch.float64) for _ in range(2))
    oi = torch.randn(7, 3, generator=g, dtype=torch.float64, requires_grad=True)
    oj = torch.randn(7, 3, generator=g, dtype=torch.float64, requires_grad=True)
    value = neighbourhood_loss(si, sj, oi, oj)
    assert abs(float(value.detach()) - _bruteforce_neighbourhood(si, sj, oi.detach(), oj.detach())) < 1e-12
    assert torch.autograd.gradcheck(lambda a, b: neighbourhood_loss(si, sj, a, b), (oi, oj))


def test_neighbourhood_loss_is_zero_for_rigid_motion_and_scale_free():
    g = torch.Generator().manual_seed(4)
    si, sj = (torch.randn(30, 3, generator=g, dtype=torch.float64) for _ in range(2))
    q, _ = torch.linalg.qr(torch.randn(3, 3, generator=g, dtype=torch.float64))
    shift = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    assert float(neighbourhood_loss(si, sj, si @ q.T + shift, sj @ q.T + shift)) < 1e-20
    oi, oj = si * 1.3 + 0.1 * torch.randn(30, 3, generator=g, dtype=torch.float64), sj * 0.9
    a = neighbourhood_loss(si, sj, oi, oj)
    b = neighbourhood_loss(si * 7.0, sj * 7.0, oi * 7.0, oj * 7.0)
    assert torch.allclose(a, b)
    assert float(a) > 0


def test_neighbourhood_loss_batched_over_steps_is_the_mean_of_each():
    g = torch.Generator().manual_seed(5)
    si, sj, oi, oj = (torch.randn(4, 9, 3, generator=g, dtype=torch.float64) for _ in range(4))
    batched = neighbourhood_loss(si, sj, oi, oj)
    each = torch.stack([neighbourhood_loss(si[s], sj[s], oi[s], oj[s]) for s in range(4)]).mean()
    assert torch.allclose(batched, each)


def test_chamfer_coverage_subset_matches_bruteforce():
    from scipy.spatial import cKDTree

    g = torch.Generator().manual_seed(6)
    pred = torch.randn(13, 3, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.randn(40, 3, generator=g, dtype=torch.float64)
    subset = torch.tensor([0, 3, 5, 7, 11, 39])
    fast = chamfer_distance(pred, target, target_tree=cKDTree(target.numpy()), form="l1",
                            coverage_subset=subset)
    d = (pred[:, None] - target[None]).pow(2).sum(-1)
    ref = d.min(1).values.sqrt().mean() + d[:, subset].min(0).values.sqrt().mean()
    assert torch.allclose(fast, ref)
    ga, = torch.autograd.grad(fast, pred)
    gb, = torch.autograd.grad(ref, pred)
    assert torch.allclose(ga, gb)


@pytest.mark.parametrize("form", ["squared", "l1"])
def test_chamfer_coverage_among_more_points_matches_bruteforce(form):
    """The target-to-prediction half against every mapped point (the samples and more), the
    other half from the samples only: values and gradients (float64 gradcheck too)."""
    g = torch.Generator().manual_seed(7)
    everything = torch.randn(21, 3, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.randn(30, 3, generator=g, dtype=torch.float64, requires_grad=True)

    def fast(allp, t):
        return chamfer_distance(allp[:8], t, form=form, coverage_pred=allp)

    red = (lambda x: x.mean()) if form == "squared" else (lambda x: x.sqrt().mean())
    d = (everything[:, None] - target[None]).pow(2).sum(-1)
    ref = red(d[:8].min(1).values) + red(d.min(0).values)
    value = fast(everything, target)
    assert torch.allclose(value, ref, rtol=1e-9, atol=1e-12)
    for a, b in zip(torch.autograd.grad(value, (everything, target)), torch.autograd.grad(ref, (everything, target))):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-12)
    # the samples alone cover worse, so the term with more points to cover from is lower
    assert value < chamfer_distance(everything[:8], target, form=form)
    assert torch.autograd.gradcheck(fast, (everything, target))


def _corners(states=4, faces=6, seed=3):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(states, faces, 3, 3, generator=g, dtype=torch.float64, requires_grad=True)


@pytest.mark.parametrize("margin,factor", [(0.5, 4.0), (0.0, 1.5)])
def test_fold_area_loss_matches_loop_value_and_gradient(margin, factor):
    from sculpt_cli.losses import fold_area_loss, fold_area_loss_bruteforce

    c = _corners()
    fast = fold_area_loss(c, margin=margin, area_factor=factor)
    ref = fold_area_loss_bruteforce(c, margin=margin, area_factor=factor)
    for a, b in zip(fast, ref):
        assert torch.allclose(a, b, rtol=1e-9, atol=1e-12)
        assert float(a.detach()) > 0  # random corners fold and resize
    g_fast = torch.autograd.grad(fast[0] + fast[1], c)[0]
    g_ref = torch.autograd.grad(ref[0] + ref[1], c)[0]
    assert torch.allclose(g_fast, g_ref, rtol=1e-6, atol=1e-9)


def test_fold_area_loss_gradcheck():
    from sculpt_cli.losses import fold_area_loss

    c = _corners(states=3, faces=4, seed=5)
    assert torch.autograd.gradcheck(lambda x: sum(fold_area_loss(x, margin=0.3, area_factor=1.2)), (c,))


def test_fold_area_loss_is_zero_for_small_rigid_motion_and_uniform_scale_and_sees_a_flip():
    import math

    from sculpt_cli.losses import fold_area_loss

    base = _corners(states=1, faces=8).detach()[0]
    a = math.radians(40)  # under acos(0.5) = 60 degrees per step
    rot = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]],
                       dtype=torch.float64)
    moved = torch.stack([base, base @ rot.T + 1.0, 3.0 * base])
    fold, area = fold_area_loss(moved)
    assert float(fold) == 0.0 and float(area) == 0.0
    reversed_ = base[:, [0, 2, 1]]  # same corners, every face turned over
    fold, _ = fold_area_loss(torch.stack([base, reversed_]))
    assert float(fold) > 1.0  # cos = -1 against a margin of 0.5
    shrunk = base.clone()
    shrunk[0] = shrunk[0].mean(0) + 0.01 * (shrunk[0] - shrunk[0].mean(0))  # one face 10^4x smaller
    _, area = fold_area_loss(torch.stack([base, shrunk]))
    assert float(area) > 0.0


@pytest.mark.parametrize("edges_from_faces", [True, False])
@pytest.mark.parametrize("where", ["every_step", "final"])
def test_pair_loss_neighbourhood_term_sees_the_mesh_edges(edges_from_faces, where):
    """A flow that doubles every point each step quadruples every squared edge length. On an
    icosahedron (all edges equal) the term is then exactly (1 - 4)^2 = 9 per step, or
    (1 - 4^T)^2 source-to-final, whichever edges the fit draws: a wrong edge wiring (a
    vertex paired with itself, a diagonal) would change it."""
    import numpy as np
    import trimesh

    from sculpt_cli.config import FitConfig
    from sculpt_cli.pipeline.fit import PairData, build_model, pair_loss

    ico = trimesh.creation.icosahedron()
    cfg = FitConfig(steps=3, edges_from_faces=edges_from_faces, neighbourhood_on=where, batch_points=16,
                    target_points=32, target_pool=64, batch_edges=40, batch_faces=20)
    rng = np.random.default_rng(0)
    data = PairData.from_meshes(ico.vertices, ico.faces, ico.vertices, ico.faces, cfg, rng, torch.device("cpu"))
    model = build_model(cfg)
    model.trajectory = lambda p, code: [p * 2.0 ** (t + 1) for t in range(cfg.steps)]
    nb = pair_loss(model, data, cfg, rng).neighbourhood
    expected = 9.0 if where == "every_step" else (1 - 4.0 ** cfg.steps) ** 2
    assert float(nb) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("edges_from_faces", [True, False])
def test_shape_terms_see_the_frames_as_written_not_the_stretched_fit_frame(edges_from_faces):
    """With blend's box alignment the fit runs on a stretched source and frame t undoes the
    fraction 1 - t/T of the stretch. An identity flow then writes frames that stretch
    progressively (source * stretch^(t/T)): the area and edge terms must see that (and
    nothing when told to watch the stretched states, or when there is no stretch)."""
    import numpy as np
    import trimesh

    from sculpt_cli.config import FitConfig
    from sculpt_cli.pipeline.fit import PairData, build_model, pair_loss

    ico = trimesh.creation.icosphere(subdivisions=2)
    stretch = np.array([1.0, 1.0, 30.0])
    base = dict(steps=4, batch_points=16, target_points=32, target_pool=64, batch_edges=40, batch_faces=60,
                edges_from_faces=edges_from_faces, fold_weight=0.0)
    model = build_model(FitConfig(**base))  # untrained: the identity map
    results = {}
    for written in (True, False):
        for pre in (stretch, None):
            cfg = FitConfig(**base, terms_in_written_frames=written)
            rng = np.random.default_rng(0)
            sv = ico.vertices * (stretch if pre is not None else 1.0)
            data = PairData.from_meshes(sv, ico.faces, ico.vertices, ico.faces, cfg, rng, torch.device("cpu"),
                                        prestretch=pre)
            terms = pair_loss(model, data, cfg, rng)
            nb, fa = terms.neighbourhood, terms.fold
            results[written, pre is not None] = (float(nb.detach()), float(fa.detach()))
    assert results[True, True][0] > 1.0 and results[True, True][1] > 1e-4  # written frames stretch
    for key in [(False, True), (True, False), (False, False)]:
        assert results[key] == (0.0, 0.0)
    scales = data.frame_scales(4)
    assert scales is None  # the last data had no stretch
    with_stretch = PairData.from_meshes(ico.vertices * stretch, ico.faces, ico.vertices, ico.faces, cfg,
                                        np.random.default_rng(0), torch.device("cpu"), prestretch=stretch)
    s = with_stretch.frame_scales(4)
    assert torch.allclose(s[0], torch.tensor(1 / stretch, dtype=torch.float32))  # state 0: the source
    assert torch.allclose(s[-1], torch.ones(3))  # the last frame is the fitted shape itself


class _StretchHalf:
    """Stands in for a fitted flow whose last step stretches the ``x > 0`` half of space 4x
    along x (every other step leaves the points where they are)."""

    steps = 8
    encode_source = False

    def encode(self, target):
        return torch.zeros(1)

    def apply_chunked(self, points, code):
        last = points * torch.where(points[:, :1] > 0, torch.tensor([4.0, 1.0, 1.0]), torch.ones(3))
        return torch.stack([points] * (self.steps - 1) + [last])


@pytest.mark.parametrize("panel", [False, True])
def test_frame_area_draws_follow_the_last_steps_surface(panel, monkeypatch):
    """With ``frame_area_share`` the drawn share of source samples is area-uniform on the
    last step's surface, not the source's: a half the flow stretches gets its stretched
    share. ``panel``: a large source followed on a fixed panel of faces drawn by area."""
    import point_cloud_utils as pcu
    import trimesh

    import sculpt_cli.pipeline.fit as fit_mod
    from sculpt_cli.config import FitConfig
    from sculpt_cli.pipeline.fit import PairData

    if panel:
        monkeypatch.setattr(fit_mod, "FRAME_ALL_VERTICES", 100)
    s = trimesh.creation.icosphere(subdivisions=4)
    v, f = np.array(s.vertices), np.asarray(s.faces)
    v[v[:, 0] < 0] *= [1.0, 1.6, 1.6]  # the left half's faces larger on the source
    cfg = FitConfig(target_pool=2000, frame_area_share=0.5)
    rng = np.random.default_rng(0)
    data = PairData.from_meshes(v, f, v, f, cfg, rng, torch.device("cpu"))
    flow = _StretchHalf()
    stretched = flow.apply_chunked(torch.as_tensor(v, dtype=torch.float32), None)[-1].double().numpy()
    # the shares of source points with x > 0 that area-uniform draws on the source and on the
    # stretched surface give, from trimesh's own samples (those on the stretched surface
    # carried back to the source triangle by their barycentric coordinates)
    source_share = (trimesh.sample.sample_surface(trimesh.Trimesh(v, f), 200_000, seed=1)[0][:, 0] > 0).mean()
    p, idx = trimesh.sample.sample_surface(trimesh.Trimesh(stretched, f, process=False), 200_000, seed=1)
    bary = trimesh.triangles.points_to_barycentric(stretched[f[idx]], p)
    expect = (np.einsum("nk,nkd->nd", bary, v[f[idx]])[:, 0] > 0).mean()
    assert expect - source_share > 0.2

    before = data.sample_source(20_000, rng, 0.5).numpy()
    assert abs((before[:, 0] > 0).mean() - source_share) < 0.02  # no update yet: source draws only
    data.update_frame_areas(flow, rng)
    pts = data.sample_source(20_000, rng, 0.5).numpy()
    plain, drawn = pts[:10_000], pts[10_000:]
    assert abs((plain[:, 0] > 0).mean() - source_share) < 0.02
    assert abs((drawn[:, 0] > 0).mean() - expect) < (0.03 if panel else 0.015)
    dist, _, _ = pcu.closest_points_on_mesh(drawn.astype(np.float64), v, f)
    assert np.abs(dist).max() < 1e-5  # drawn on the source's own triangles


def test_frame_area_draws_start_at_frame_area_start():
    """Before ``frame_area_start`` a fit is the source-area fit to the bit; after it the
    draws change (and so does the fit)."""
    import trimesh

    from sculpt_cli.config import FitConfig
    from sculpt_cli.pipeline.fit import fit_flow

    s = trimesh.creation.icosphere(subdivisions=2)
    box = trimesh.creation.box(extents=(1.6, 1.0, 0.7)).subdivide().subdivide()
    base = dict(iterations=30, hidden=16, code_dim=8, batch_points=64, batch_faces=16, target_points=128,
                target_pool=1000, encoder_points=64, threads=1, frame_area_every=10)

    def params(**kw):
        fit = fit_flow(s.vertices, s.faces, box.vertices, box.faces, FitConfig(**{**base, **kw}))
        return torch.cat([p.detach().flatten() for p in fit.model.parameters()])

    plain = params(frame_area_share=0.0)
    assert torch.equal(params(frame_area_share=0.5, frame_area_start=100), plain)
    assert not torch.equal(params(frame_area_share=0.5, frame_area_start=15), plain)


def _bruteforce_pace(states):
    steps = len(states) - 1
    final = [float(((states[-1][i] - states[0][i]) ** 2).sum()) ** 0.5 for i in range(states.shape[1])]
    num = 0.0
    for t in range(1, steps):
        for i in range(states.shape[1]):
            r = float(((states[t][i] - states[0][i]) ** 2).sum()) ** 0.5
            num += (r - t / steps * final[i]) ** 2
    return (num / ((steps - 1) * states.shape[1])) / (sum(x * x for x in final) / len(final))


def test_pace_loss_matches_loop_and_gradcheck():
    g = torch.Generator().manual_seed(5)
    p0, pt = (torch.randn(1, 6, 3, generator=g, dtype=torch.float64) for _ in range(2))
    mid = torch.randn(4, 6, 3, generator=g, dtype=torch.float64, requires_grad=True)
    states = torch.cat([p0, mid, pt])
    assert abs(float(pace_loss(states).detach()) - _bruteforce_pace(states.detach())) < 1e-12
    # the frames between are what it shapes: gradients through them, none into where the points end
    assert torch.autograd.gradcheck(lambda m: pace_loss(torch.cat([p0, m, pt])), (mid,))
    end = pt.clone().requires_grad_(True)
    pace_loss(torch.cat([p0, mid, end])).backward()
    assert float(end.grad.abs().max()) == 0.0


def test_pace_loss_is_zero_on_an_even_pace_and_scale_free():
    g = torch.Generator().manual_seed(6)
    p0 = torch.randn(20, 3, generator=g, dtype=torch.float64)
    d = torch.randn(20, 3, generator=g, dtype=torch.float64)
    share = torch.arange(0, 9, dtype=torch.float64)[:, None, None] / 8
    straight = p0 + share * d  # every point t/T of its way at frame t
    assert float(pace_loss(straight)) < 1e-20
    # a curved way at the same distances from the source is as even
    q, _ = torch.linalg.qr(torch.randn(3, 3, generator=g, dtype=torch.float64))
    curved = straight.clone()
    curved[4] = p0 + (share[4] * d) @ q.T
    assert float(pace_loss(curved)) < 1e-20
    late = p0 + share ** 3 * d  # most of the way in the last steps
    assert float(pace_loss(late)) > 0.05
    assert torch.allclose(pace_loss(late * 7.0), pace_loss(late))
    assert float(pace_loss(straight[:2])) == 0.0  # one step: nothing between


def _bruteforce_volume_loss(corners, faces_total, expected, floor):
    """Loop reference: each frame's volume from its faces' tetrahedra about their corners' mean."""
    cost = 0.0
    for t in range(1, len(corners)):
        o = corners[t].reshape(-1, 3).mean(0)
        vol = 0.0
        for a, b, c in corners[t]:
            vol += float(np.dot(a - o, np.cross(b - o, c - o))) / 6.0
        vol *= faces_total / len(corners[t])
        cost += max(floor - vol / float(expected[t]), 0.0) ** 2
    return cost / (len(corners) - 1)


def test_volume_loss_matches_loop_and_gradcheck():
    g = torch.Generator().manual_seed(7)
    corners = torch.randn(4, 10, 3, 3, generator=g, dtype=torch.float64)
    expected = torch.tensor([1.0, 2.0, 0.5, 3.0], dtype=torch.float64)
    for floor in (0.5, 1.0):
        got = float(volume_loss(corners, 40, expected, floor))
        assert got == pytest.approx(_bruteforce_volume_loss(corners.numpy(), 40, expected.numpy(), floor), abs=1e-12)
    assert float(volume_loss(corners, 40, expected, 1.0)) > 0  # random faces enclose nothing much
    mid = corners[1:].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda m: volume_loss(torch.cat([corners[:1], m]), 40, expected, 1.0), (mid,))


def test_volume_loss_is_exact_on_every_face_and_sees_a_surface_turned_inside_out():
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=2)
    tri = torch.as_tensor(ball.vertices[ball.faces], dtype=torch.float64)  # (F, 3, 3)
    volume = float(ball.volume)
    frames = torch.stack([tri, tri * 2.0, tri + 5.0])  # the source, grown 2x, moved
    # every face followed: the estimate is the enclosed volume, wherever the surface is
    expected = torch.tensor([volume, 8 * volume, volume], dtype=torch.float64)
    assert float(volume_loss(frames, len(tri), expected, 1.0)) < 1e-20
    assert float(volume_loss(frames, len(tri), expected * 1.9, 0.5)) < 1e-20  # 0.53 of it: above the floor
    inside_out = frames.clone()
    inside_out[2] = tri[:, [0, 2, 1]]  # the same surface wound the other way: -1 of its volume
    assert float(volume_loss(inside_out, len(tri), expected, 0.5)) == pytest.approx((0.5 + 1.0) ** 2 / 2)


def _random_normals(g, n):
    return torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=1).numpy()


@pytest.mark.parametrize("form", ["squared", "l1"])
def test_chamfer_facing_rule_matches_bruteforce(form):
    """With ``facing_weight`` a covering target point whose nearest prediction point faces
    away is paired with the point nearest in (position, weight * normal) space; unknown
    (NaN) normals never face away and are never re-paired to. Values and gradients against
    the one-point-at-a-time reference, and a float64 gradcheck."""
    g = torch.Generator().manual_seed(11)
    pred = torch.randn(19, 3, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.randn(27, 3, generator=g, dtype=torch.float64, requires_grad=True)
    pn, tn = _random_normals(g, 19), _random_normals(g, 27)
    pn[[2, 9]] = np.nan

    def fast(p, t):
        return chamfer_distance(p, t, form=form, facing_weight=0.7, cover_normals=tn, among_normals=pn)

    value = fast(pred, target)
    ref = chamfer_distance_bruteforce(pred, target, form, facing_weight=0.7, target_normals=tn, pred_normals=pn)
    assert torch.allclose(value, ref, rtol=1e-9, atol=1e-12)
    for a, b in zip(torch.autograd.grad(value, (pred, target)), torch.autograd.grad(ref, (pred, target))):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-12)
    # random normals: about half the plain pairs face away, so the rule changes the term
    plain = chamfer_distance(pred, target, form=form)
    assert not torch.allclose(value, plain)
    assert torch.autograd.gradcheck(fast, (pred, target))
    # with_plain: the same value, and beside it the term with every point's plain nearest
    both = chamfer_distance(pred, target, form=form, facing_weight=0.7, cover_normals=tn, among_normals=pn,
                            with_plain=True)
    assert torch.equal(both[0], value) and torch.equal(both[1], plain.detach()) and not both[1].requires_grad
    without = chamfer_distance(pred, target, form=form, with_plain=True)
    assert torch.equal(without[0], plain) and torch.equal(without[1], plain.detach())


def test_facing_rule_pairs_the_inside_of_a_wall_with_surface_that_faces_it():
    """A target point on the inside of a thin wall whose nearest candidate is the outside
    just behind it (facing away) is paired with the farther candidate facing its way; a
    point whose nearest faces its way keeps it, and so does every point without the rule."""
    from sculpt_cli.losses.chamfer import _facing

    among = np.array([[0.0, 0.0, 0.02],    # outside of the wall, facing +z
                      [0.3, 0.0, -0.2],    # farther, facing -z like the inner wall
                      [5.0, 0.0, 0.0]])    # far away, facing -z too
    among_n = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, -1.0]])
    cover = np.array([[0.0, 0.0, 0.0],     # inner wall, facing -z
                      [0.0, 0.0, 0.05]])   # above the outside, facing +z
    cover_n = np.array([[0, 0, -1.0], [0, 0, 1.0]])
    plain = np.array([0, 0])
    assert list(_facing(among, cover, plain, among_n, cover_n, 0.2)) == [1, 0]
    # a rule too weak to outweigh the extra distance keeps the plain pair
    assert list(_facing(among, cover, plain, among_n, cover_n, 0.01)) == [0, 0]


def test_panel_stand_ins_never_take_the_normal_across_a_thin_wall(monkeypatch):
    """A large source followed on a panel gives every other face the last-step normal of a
    panel face facing its way: on a hollow ball with a wall 2 % of its size thick, the
    nearest panel face by position alone is often across the wall."""
    import trimesh

    import sculpt_cli.pipeline.fit as fit_mod
    from sculpt_cli.geometry.sampling import SurfaceSampler, unit_normals
    from sculpt_cli.pipeline.fit import _FramePanel

    monkeypatch.setattr(fit_mod, "FRAME_ALL_VERTICES", 100)
    monkeypatch.setattr(fit_mod, "FRAME_PANEL_FACES", 200)
    outer = trimesh.creation.icosphere(subdivisions=4)
    inner = trimesh.creation.icosphere(subdivisions=4)
    inner.vertices *= 0.98
    inner.faces = inner.faces[:, ::-1]
    shell = trimesh.util.concatenate([outer, inner])
    v, f = np.asarray(shell.vertices), np.asarray(shell.faces)
    panel = _FramePanel(SurfaceSampler(v, f), np.random.default_rng(0))
    stand_in = panel.stand_in()
    n = unit_normals(v, f)
    assert len(panel.faces) < len(f) and stand_in.shape == (len(f),)
    assert np.all(np.einsum("ij,ij->i", n, n[stand_in]) > 0.5)
    centroids = v[f].mean(axis=1)
    by_position = panel.faces[fit_mod.cKDTree(centroids[panel.faces]).query(centroids)[1]]
    assert np.mean(np.einsum("ij,ij->i", n, n[by_position]) < 0) > 0.05  # what the normals avoid


def test_volume_path_runs_from_the_source_as_written_or_fitted_to_the_target():
    """The volume term's expected volumes: frame 0 the source as blend writes it (its box
    stretch undone) or as the fit sees it (every stretch applied), frame T the target's, and
    geometric between; none for an open surface."""
    import trimesh

    from sculpt_cli.config import FitConfig
    from sculpt_cli.pipeline.fit import PairData, ShapeData

    rng = np.random.default_rng(0)
    cfg = FitConfig(target_pool=256)
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])  # volume 1
    ball = trimesh.creation.icosphere(subdivisions=2)
    pre = np.array([2.0, 1.0, 1.0])  # blend's box alignment, already in the source's vertices
    source = ShapeData(box.vertices * pre, box.faces, cfg, rng, "cpu")
    target = ShapeData(ball.vertices, ball.faces, cfg, rng, "cpu")
    pair = PairData(source, target, stretch=[1.0, 3.0, 1.0], prestretch=pre)
    written, fitted = pair.volume_path(4, True), pair.volume_path(4, False)
    assert float(written[0]) == pytest.approx(1.0, rel=1e-6)
    assert float(fitted[0]) == pytest.approx(6.0, rel=1e-6)
    assert float(written[-1]) == pytest.approx(ball.volume, rel=1e-6) == float(fitted[-1])
    assert float(written[2]) == pytest.approx((1.0 * ball.volume) ** 0.5, rel=1e-6)
    open_source = ShapeData(box.vertices, box.faces[1:], cfg, rng, "cpu")
    assert PairData(open_source, target).volume_path(4, True) is None
