"""Truth tests of the Bezier-patch teapot tessellator (mirrorenv.geometry.teapot).

Every expected value is a property of Bezier patches or of the Newell data, not a
number copied from a previous run: corners interpolate control points, patch edges
depend only on boundary control points, the triangle area converges as O(1/n^2) to
the quadrature of |dP/du x dP/dv|, and a closed, outward-oriented surface has winding
number 1 inside and 0 outside.
"""

import numpy as np
import pytest

from mirrorenv.geometry import teapot
from mirrorenv.geometry.shapes import TriangleMesh


def winding_number(mesh: TriangleMesh, q) -> float:
    """Generalized winding number of ``mesh`` at ``q``: the signed solid angle of the
    triangles (Van Oosterom and Strackee 1983) over 4 pi."""
    p = mesh.vertices[mesh.faces] - np.asarray(q, float)
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
           + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
    return float(2.0 * np.arctan2(num, den).sum() / (4.0 * np.pi))


def grid(mesh: TriangleMesh, n: int, a):
    """Per-patch view of a per-vertex array: (32, n + 1, n + 1, ...)."""
    return a.reshape(32, n + 1, n + 1, *a.shape[1:])


EDGES = {"u0": lambda g: g[0], "u1": lambda g: g[-1],
         "v0": lambda g: g[:, 0], "v1": lambda g: g[:, -1]}


def shared_edges():
    """Pairs of patch edges with the same 4 boundary control points (same or reversed
    order): ``(k, edge, k2, edge2, reversed)``. A property of the data alone."""
    C = teapot.load_patches()
    E = [(k, e) for k in range(len(C)) for e in EDGES]
    out = []
    for i, (k, e) in enumerate(E):
        c = EDGES[e](C[k])
        for k2, e2 in E[i + 1:]:
            c2 = EDGES[e2](C[k2])
            for rev in (False, True):
                if np.array_equal(c, c2[::-1] if rev else c2):
                    out.append((k, e, k2, e2, rev))
                    break
    return out


def test01_load_patches():
    C = teapot.load_patches()
    assert C.shape == (32, 4, 4, 3)
    # The classic data: bottom at z = 0, knob top at z = 3.15.
    assert C[..., 2].min() == 0.0 and C[..., 2].max() == 3.15


def test02_bernstein_basis():
    t = np.linspace(0, 1, 101)
    b, db = teapot.bernstein3(t)
    assert np.allclose(b.sum(-1), 1.0, atol=1e-15)       # partition of unity
    assert np.allclose(db.sum(-1), 0.0, atol=1e-14)
    # Central differences are exact for quadratics and carry h^2/6 |f'''| <= 1e-5 * 3
    # here for cubics (|f'''| <= 18 for the basis, h = 1e-3).
    h = 1e-3
    tt = np.linspace(0.1, 0.9, 9)
    fd = (teapot.bernstein3(tt + h)[0] - teapot.bernstein3(tt - h)[0]) / (2 * h)
    assert np.allclose(fd, teapot.bernstein3(tt)[1], atol=18 * h * h / 6 + 1e-9)


def test03_vertices_on_patches_and_corners():
    n = 4
    mesh = teapot.tessellate(n, y_up=False)
    C = teapot.load_patches()
    V = grid(mesh, n, mesh.vertices)
    assert mesh.vertices.shape == (32 * (n + 1) ** 2, 3)
    # Bezier patches interpolate their corner control points.
    for (i, j) in ((0, 0), (0, 3), (3, 0), (3, 3)):
        gi, gj = i * n // 3, j * n // 3
        assert np.allclose(V[:, gi, gj], C[:, i, j], atol=1e-12)
    # Vertex (i, j) of patch k is P_k(i/n, j/n).
    k = 9
    u, v = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    assert np.allclose(V[k], teapot.eval_patch(C[k], u, v)[0], atol=1e-12)
    # Texture coordinates are the patch parameters.
    T = grid(mesh, n, mesh.texcoords)
    assert np.allclose(T[k, ..., 0], u) and np.allclose(T[k, ..., 1], v)


def test04_no_cracks():
    pairs = shared_edges()
    # 128 patch edges; 16 are free (rim lip, lid edge, handle and spout ends) and the
    # 4 collapsed knob-top edges coincide with each other and with the bottom's ones.
    assert len(pairs) >= 48
    n = 6
    mesh = teapot.tessellate(n)
    V, N = grid(mesh, n, mesh.vertices), grid(mesh, n, mesh.normals)
    for k, e, k2, e2, rev in pairs:
        p, p2 = EDGES[e](V[k]), EDGES[e2](V[k2])
        m, m2 = EDGES[e](N[k]), EDGES[e2](N[k2])
        if rev:
            p2, m2 = p2[::-1], m2[::-1]
        assert np.abs(p - p2).max() < 1e-6, (k, e, k2, e2)
        # The Newell teapot is tangent-plane continuous across its shared edges, so
        # the analytic normals of both sides agree to rounding (0.01 degrees leaves
        # room for the degenerate-edge limit rule).
        cos = np.clip((m * m2).sum(-1), -1, 1)
        assert np.degrees(np.arccos(cos)).max() < 1e-2, (k, e, k2, e2)


@pytest.mark.parametrize("n", [2, 6, 16])
def test05_normals_unit_and_consistent_with_faces(n):
    mesh = teapot.tessellate(n)
    assert np.all(np.isfinite(mesh.normals))
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-12)
    fn = mesh.face_normals()
    assert np.all(np.linalg.norm(fn, axis=1) > 0)            # degenerate faces dropped
    # Each face's winding agrees with the analytic normals at its three vertices once
    # the cells are smaller than the spout lip's fold (patches 18, 19 turn over within
    # about 1/5 of their parameter range, so n >= 6). Coarser grids still agree on
    # average over each patch.
    dots = np.einsum("fk,fvk->fv", fn, mesh.normals[mesh.faces])
    if n >= 6:
        assert np.all(dots > 0)
    patch = mesh.faces[:, 0] // (n + 1) ** 2
    per_patch = np.bincount(patch, weights=dots.sum(1), minlength=32)
    assert np.all(per_patch > 0)


def test06_degenerate_edges():
    n = 8
    mesh = teapot.tessellate(n)
    top = mesh.vertices[:, 1] > 3.15 - 1e-9
    bottom = np.linalg.norm(mesh.vertices, axis=1) < 1e-9
    assert top.sum() == 4 * (n + 1) and bottom.sum() == 4 * (n + 1)   # 4 collapsed edges each
    # Knob top and bottom centre are flat points of surfaces of revolution: the normal
    # is the axis, +Y on the top and -Y at the bottom.
    assert np.allclose(mesh.normals[top], [0, 1, 0], atol=1e-9)
    assert np.allclose(mesh.normals[bottom], [0, -1, 0], atol=1e-9)
    # The limit rule is the limit: a sample a hair off the collapsed edge agrees.
    C = teapot.load_patches() @ teapot.Z_UP_TO_Y_UP.T
    for k in (20, 28):                                        # knob, bottom
        v = np.linspace(0, 1, 7)
        at = teapot.patch_normals(C[k], np.zeros(7), v)
        near = teapot.patch_normals(C[k], np.full(7, 1e-6), v)
        assert np.allclose(at, near, atol=1e-5)


def test07_outward_orientation():
    mesh = teapot.tessellate(8)
    # Inside the body, the knob, the handle tube and the spout the winding number is
    # 1 for outward normals (-1 if they pointed in); the openings (spout tip, lid gap,
    # tube ends inside the body) subtend at most a few percent of the sphere here.
    for q in [(0, 1.2, 0), (0, 0.05, 0), (0, 2.9, 0), (-2.6, 1.25, 0), (2.6, 1.6, 0)]:
        assert abs(winding_number(mesh, q) - 1.0) < 0.06, q
    for q in [(0, 5, 0), (5, 1, 0), (0, 1.2, 3)]:
        assert abs(winding_number(mesh, q)) < 0.02, q


def test08_area_converges_quadratically():
    exact = teapot.surface_area(order=24)
    # The quadrature itself has converged (the integrand is smooth except for a
    # |h| factor at the collapsed edges, which it sees from one side only).
    assert abs(teapot.surface_area(order=40) - exact) < 1e-6 * exact
    err = [exact - teapot.tessellate(n).area() for n in (4, 8, 16, 32)]
    # Inscribed triangles under-estimate the area, with error ~ c/n^2: each halving
    # of the cell size divides the error by ~4.
    assert all(e > 0 for e in err)
    ratios = [err[i] / err[i + 1] for i in range(3)]
    assert all(3.5 < r < 4.5 for r in ratios), ratios
    assert err[-1] / exact < 1e-3


def test09_bounding_box():
    # Grids nest (n divides 2n), so the bounding boxes grow monotonically towards the
    # surface's; the extreme height values are corners, exact at every n.
    prev = None
    for n in (2, 4, 8, 16, 64):
        lo, hi = teapot.tessellate(n).bbox()
        assert lo[1] == pytest.approx(0.0, abs=1e-12) and hi[1] == pytest.approx(3.15, abs=1e-12)
        if prev is not None:
            assert np.all(lo <= prev[0] + 1e-12) and np.all(hi >= prev[1] - 1e-12)
        prev = (lo, hi)
    lo16, hi16 = teapot.tessellate(16).bbox()
    assert np.abs(hi16 - prev[1]).max() < 1e-3 and np.abs(lo16 - prev[0]).max() < 1e-3
    # Handle at -X (outermost control point x = -3 is a patch corner), spout at +X.
    assert prev[0][0] == pytest.approx(-3.0, abs=1e-12) and prev[1][0] > 3.4


def test10_frames_and_vertical_scale():
    a = teapot.tessellate(3, y_up=False)
    b = teapot.tessellate(3)
    assert np.allclose(b.vertices, a.vertices @ teapot.Z_UP_TO_Y_UP.T, atol=1e-12)
    assert np.allclose(b.normals, a.normals @ teapot.Z_UP_TO_Y_UP.T, atol=1e-12)
    s = teapot.tessellate(6, vertical_scale=0.75)
    assert s.bbox()[1][1] == pytest.approx(0.75 * 3.15, abs=1e-12)
    # A non-uniform scale changes normals as the inverse transpose; the analytic
    # normals of the scaled control net must match that.
    ref = teapot.tessellate(6)
    m = ref.normals * np.array([1.0, 1.0 / 0.75, 1.0])
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    assert np.allclose(s.normals, m, atol=1e-9)


def test11_errors():
    with pytest.raises(ValueError, match="n: must be a positive integer"):
        teapot.tessellate(0)
    with pytest.raises(ValueError, match="vertical_scale: must be positive"):
        teapot.tessellate(4, vertical_scale=0)


def test12_ply_and_mitsuba_mesh(variant_llvm_ad_rgb, tmp_path):
    import mitsuba as mi
    mesh = teapot.tessellate(5)
    path = mesh.write_ply(tmp_path / "teapot.ply")
    ply = mi.load_dict({"type": "ply", "filename": str(path)})
    direct = mesh.to_mitsuba("teapot")
    for m in (ply, direct):
        p = mi.traverse(m)
        assert m.face_count() == len(mesh.faces)
        assert np.allclose(np.array(p["vertex_positions"]).reshape(-1, 3), mesh.vertices, atol=1e-6)
        assert np.allclose(np.array(p["vertex_normals"]).reshape(-1, 3), mesh.normals, atol=1e-6)
        assert np.allclose(np.array(p["faces"]).reshape(-1, 3), mesh.faces)
        # float32 storage: area to ~1e-6 relative.
        assert float(m.surface_area()[0]) == pytest.approx(mesh.area(), rel=1e-5)
