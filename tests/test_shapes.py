"""Truth tests of mirrorenv.geometry.shapes: surfaces of revolution against the closed-form area
and volume of a faceted cylinder, orientation, and the PLY writer through Mitsuba."""

import numpy as np
import pytest

from mirrorenv.geometry import shapes


def volume(mesh):
    """Divergence theorem: sum of p0 . (p1 x p2) / 6 over the faces (exact for a closed,
    consistently oriented triangle mesh; positive for outward orientation)."""
    p = mesh.vertices[mesh.faces]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def can(R=0.5, H=2.0):
    # Repeated points make creases: the bottom, wall and lid get their own normals.
    return [(0, 0), (R, 0), (R, 0), (R, H), (R, H), (0, H)]


def test01_cylinder_area_closed_form():
    R, H, S = 0.7, 1.3, 24
    mesh = shapes.revolve([(R, 0), (R, H)], segments=S)
    # A prism over a regular S-gon inscribed in the circle of radius R.
    assert mesh.area() == pytest.approx(S * 2 * R * np.sin(np.pi / S) * H, rel=1e-12)
    assert mesh.vertices.shape == (2 * (S + 1), 3)
    # Wall normals are radial and horizontal.
    radial = mesh.vertices * [1, 0, 1] / R
    assert np.allclose(mesh.normals, radial, atol=1e-12)


def test02_closed_can_volume_and_orientation():
    R, H, S = 0.5, 2.0, 32
    mesh = shapes.revolve(can(R, H), segments=S)
    # Exact volume of the prism: S triangles of area R^2 sin(2 pi / S) / 2, times H.
    assert volume(mesh) == pytest.approx(S * 0.5 * R * R * np.sin(2 * np.pi / S) * H, rel=1e-12)
    fn = mesh.face_normals()
    assert np.all(np.einsum("fk,fvk->fv", fn, mesh.normals[mesh.faces]) > 0)
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    bottom = (mesh.vertices[:, 1] == 0) & (np.arange(len(mesh.vertices)) < 2 * (S + 1))
    assert np.allclose(mesh.normals[bottom], [0, -1, 0])
    top = mesh.vertices[:, 1] == H
    assert np.allclose(mesh.normals[top][-(S + 1):], [0, 1, 0])


def test03_texcoords_and_seam():
    mesh = shapes.revolve([(1, 0), (1, 1), (0.5, 2)], segments=8)
    t = mesh.texcoords.reshape(3, 9, 2)
    assert np.allclose(t[0, :, 0], np.linspace(0, 1, 9)) and np.allclose(t[:, 0, 1], [0, 0.5, 1])
    v = mesh.vertices.reshape(3, 9, 3)
    assert np.allclose(v[:, 0], v[:, -1])           # seam duplicated, not welded
    # phi runs from +X towards -Z.
    assert np.allclose(v[0, 2], [0, 0, -1], atol=1e-12)


def test04_errors():
    with pytest.raises(ValueError, match="profile: expected"):
        shapes.revolve([(1, 0)])
    with pytest.raises(ValueError, match="profile: radii must be non-negative"):
        shapes.revolve([(-1, 0), (1, 1)])
    with pytest.raises(ValueError, match="segments: need at least 3"):
        shapes.revolve([(1, 0), (1, 1)], segments=2)


def test05_ply_roundtrip_with_texcoords(variant_llvm_ad_rgb, tmp_path):
    import mitsuba as mi
    mesh = shapes.revolve(can(), segments=12)
    path = mesh.write_ply(tmp_path / "can.ply")
    m = mi.load_dict({"type": "ply", "filename": str(path)})
    p = mi.traverse(m)
    assert m.has_vertex_texcoords() and m.has_vertex_normals()
    assert np.allclose(np.array(p["vertex_texcoords"]).reshape(-1, 2), mesh.texcoords, atol=1e-6)
    assert np.allclose(np.array(p["vertex_positions"]).reshape(-1, 3), mesh.vertices, atol=1e-6)
    assert m.face_count() == len(mesh.faces)
    assert not list(tmp_path.glob(".*"))            # the atomic write left no temporary
