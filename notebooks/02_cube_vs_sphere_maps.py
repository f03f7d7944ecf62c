# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Cube maps versus sphere maps
#
# Two ways to store the environment `E(r)` as images, and what each does to the sphere
# of directions:
#
# * **cube map** (Greene 1986; OpenGL's `GL_TEXTURE_CUBE_MAP`): project `r` onto the
#   unit cube; the component of largest magnitude picks one of six faces, the other two
#   index into it (`mirrorenv.forms.mapping.cube_face_uv`);
# * **sphere map** (OpenGL's `GL_SPHERE_MAP`, a photograph of a mirror ball):
#   `m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)`, `s = rx/m + 1/2`, `t = ry/m + 1/2`
#   (`mirrorenv.forms.mapping.sphere_map_st`): all directions in one disk, `+z` at the centre,
#   `-z` smeared over the whole rim.
#
# This notebook draws both indexings on a direction-coded test function and checks them
# against OpenGL's table, measures the solid angle per texel of each, quantifies the
# sphere map's resolution against the angle from its centre direction (and compares it
# with the analytic curves), and converts a real HDRI lat-long -> cube -> lat-long and
# lat-long -> sphere -> lat-long to see where each round trip loses detail.
#
# `QUALITY` sets the diagram resolution and the conversion filter (0 for CI).

# %%
QUALITY = 0          # 0: CI (64-texel diagrams); 1: 128; 2: 256 and 8x8 conversion sub-samples
N = [64, 128, 256][QUALITY]       # cube-face and sphere-map size of the diagrams
SAMPLES = [4, 4, 8][QUALITY]      # sub-samples per texel axis in the HDRI conversions
HDRI = "courtyard"   # a bundled HDRI, by name (mirrorenv.data.hdri): works from any folder

# %%
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv.forms import mapping
from mirrorenv.io import cubelayouts
from mirrorenv.tools import convert
from mirrorenv.io.images import linear_to_srgb

def to_np(v):
    # Dr.Jit 3-vector of width n -> (n, 3) NumPy
    return np.array(v).T

def angle_deg(a, b):
    # angle between unit vectors, rows of a and b (..., 3)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))
print(mi.variant())

# %% [markdown]
# ## 1. The indexing, drawn
#
# The test function colours a local direction `d` (Mitsuba's frame, +Y up) by
# `(1 + d)/2` (+X red, +Y green, +Z blue) and draws the 30-degree lines of latitude and
# longitude in dark. Every texel of a cube face and of a sphere map gets the colour of
# the direction at its centre, found with the *inverse* mappings
# (`mapping.cube_direction`, `mapping.sphere_map_direction`); the pictures therefore show
# what the forward lookups will read back.
#
# OpenGL's cube frame is left-handed seen from inside, so it is the local frame mirrored
# in x (`mapping.local_to_cube`: `d_cube = (-x, y, z)`); the faces below are named in the
# cube frame, as in OpenGL's table.

# %%
LINE = max(0.6, 180.0 / N)    # line half-width in degrees: about half a texel of the sphere map

def test_function(d):
    # (n, 3) unit local directions -> (n, 3) colours
    c = 0.5 * (1.0 + d)
    theta = np.degrees(np.arccos(np.clip(d[:, 1], -1, 1)))          # from +Y
    phi = np.degrees(np.arctan2(d[:, 0], -d[:, 2])) % 360.0         # envmap's longitude
    near = lambda a: np.abs((a + 15.0) % 30.0 - 15.0) < LINE
    line = near(theta) | (near(phi) & (np.minimum(theta, 180 - theta) > 12))
    return np.where(line[:, None], 0.15 * c, c)

jj, ii = np.mgrid[0:N, 0:N]                   # row j, column i of a face / sphere map
uv = mi.Point2f(((ii + 0.5) / N).ravel(), ((jj + 0.5) / N).ravel())
face_dir = np.zeros((6, N, N, 3))             # cube-frame directions of the texel centres
face_rgb = np.zeros((6, N, N, 3))
for f in range(6):
    d_cube = mapping.cube_direction(mi.UInt32(f), uv)
    face_dir[f] = to_np(d_cube).reshape(N, N, 3)
    face_rgb[f] = test_function(to_np(mapping.cube_to_local(d_cube))).reshape(N, N, 3)

# OpenGL's table 8.19, written out as in the specification: (sc, tc, ma) per major axis.
GL_TABLE = [("+x", lambda r: (-r[2], -r[1], r[0])), ("-x", lambda r: (r[2], -r[1], r[0])),
            ("+y", lambda r: (r[0], r[2], r[1])), ("-y", lambda r: (r[0], -r[2], r[1])),
            ("+z", lambda r: (r[0], -r[1], r[2])), ("-z", lambda r: (-r[0], -r[1], r[2]))]
GL_TEXT = ["sc=-rz tc=-ry", "sc=+rz tc=-ry", "sc=+rx tc=+rz",
           "sc=+rx tc=-rz", "sc=+rx tc=-ry", "sc=-rx tc=-ry"]

rng = np.random.default_rng(1)
r = rng.normal(size=(20000, 3)); r /= np.linalg.norm(r, axis=1, keepdims=True)
a = np.abs(r)
gl_face = np.where((a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2]), np.where(r[:, 0] >= 0, 0, 1),
                   np.where(a[:, 1] >= a[:, 2], np.where(r[:, 1] >= 0, 2, 3), np.where(r[:, 2] >= 0, 4, 5)))
gl_st = np.zeros((len(r), 2))
for f, (_, row) in enumerate(GL_TABLE):
    sc, tc, ma = row(r.T)
    m = gl_face == f
    gl_st[m] = np.stack([(sc / np.abs(ma) + 1) / 2, (tc / np.abs(ma) + 1) / 2], -1)[m]
f_ours, uv_ours = mapping.cube_face_uv(mi.Vector3f(r.T))
table_face_ok = np.array_equal(np.array(f_ours), gl_face)
table_uv_err = np.abs(to_np(uv_ours)[:, :2] - gl_st).max()
# Round trip of every texel centre: cube_face_uv(cube_direction(f, uv)) = (f, uv).
rt_face, rt_uv = mapping.cube_face_uv(mi.Vector3f(face_dir.reshape(-1, 3).T))
texel_face_ok = np.array_equal(np.array(rt_face), np.repeat(np.arange(6), N * N))
texel_uv_err = np.abs(to_np(rt_uv)[:, :2] - np.tile(to_np(uv)[:, :2], (6, 1))).max()
print(f"cube_face_uv vs OpenGL's table on {len(r)} random directions: faces equal: "
      f"{table_face_ok}, max |uv| difference {table_uv_err:.1e}")
print(f"texel centres round trip: faces equal: {texel_face_ok}, max |uv| error {texel_uv_err:.1e}")

# %% [markdown]
# The faces laid out as a horizontal cross, each in its stored orientation (`s` along
# the columns, `t` down the rows, row 0 at the top). If the layout is right, the cross
# is seamless: the angle between the directions of two texels facing each other across
# a seam is the same as between two neighbours inside a face.

# %%
CROSS = {(0, 1): 2, (1, 0): 1, (1, 1): 4, (1, 2): 0, (1, 3): 5, (2, 1): 3}   # (row, col) -> face
canvas = np.ones((3 * N, 4 * N, 3))
for (rw, cl), f in CROSS.items():
    canvas[rw * N:(rw + 1) * N, cl * N:(cl + 1) * N] = face_rgb[f]
fig, ax = plt.subplots(1, 1, figsize=(10, 7.8))
ax.imshow(canvas, interpolation="nearest")
for (rw, cl), f in CROSS.items():
    x0, y0 = cl * N, rw * N
    ax.text(x0 + N / 2, y0 + N / 2, f"{cubelayouts.FACES[f]} (face {f})\n{GL_TEXT[f]}",
            ha="center", va="center", fontsize=9, color="black",
            bbox=dict(facecolor="white", alpha=0.75, lw=0))
    ax.annotate("", xy=(x0 + 0.4 * N, y0 + 0.07 * N), xytext=(x0 + 0.05 * N, y0 + 0.07 * N),
                arrowprops=dict(arrowstyle="->", color="white", lw=1.5))
    ax.annotate("", xy=(x0 + 0.05 * N, y0 + 0.42 * N), xytext=(x0 + 0.05 * N, y0 + 0.07 * N),
                arrowprops=dict(arrowstyle="->", color="white", lw=1.5))
    ax.text(x0 + 0.42 * N, y0 + 0.07 * N, "s", color="white", va="center", fontsize=10)
    ax.text(x0 + 0.05 * N, y0 + 0.5 * N, "t", color="white", ha="center", fontsize=10)
ax.set_title("cube map of the test function (OpenGL faces, horizontal cross)")
ax.axis("off")
plt.show()

# Seams of the cross: (face on the left/top, face on the right/bottom, horizontal?)
seams = [(1, 4, True), (4, 0, True), (0, 5, True), (5, 1, True), (2, 4, False), (4, 3, False)]
seam_step = []
for fa, fb, horizontal in seams:
    if horizontal:
        seam_step.append(angle_deg(face_dir[fa][:, -1], face_dir[fb][:, 0]).max())
    else:
        seam_step.append(angle_deg(face_dir[fa][-1, :], face_dir[fb][0, :]).max())
# The step between the last two texels of a face, next to the edge (the smallest steps
# of a face: a texel there subtends less, by (1 + a^2 + b^2)^(3/2)).
edge_step = angle_deg(face_dir[:, :, -1], face_dir[:, :, -2]).max()
print(f"largest angle between neighbouring texel centres: across the cross's seams "
      f"{max(seam_step):.3f} deg, between a face's last two columns {edge_step:.3f} deg, "
      f"at a face's centre {np.degrees(2.0 / N):.3f} deg")

# %% [markdown]
# The sphere map of the same function: row 0 at the top is `t = 1`. The circles are the
# directions at angle `alpha` from the centre direction +Z, at disk radius
# `sin(alpha / 2)` (the ball's normal is half-way between the viewer and `r`).

# %%
st = mi.Point2f(((ii + 0.5) / N).ravel(), (1.0 - (jj + 0.5) / N).ravel())
r_sph, valid = mapping.sphere_map_direction(st)
in_disk = np.array(valid).reshape(N, N)
sph_dir = to_np(mapping.sphere_to_local(r_sph)).reshape(N, N, 3)
sph_rgb = np.where(in_disk[..., None], test_function(sph_dir.reshape(-1, 3)).reshape(N, N, 3), 1.0)

# Where the axes land: (column, row) in texels, from sphere_map_st.
axes_local = {"+X": (1, 0, 0), "+Y": (0, 1, 0), "+Z": (0, 0, 1), "-X": (-1, 0, 0), "-Y": (0, -1, 0)}
st_axes = to_np(mapping.sphere_map_st(mapping.local_to_sphere(mi.Vector3f(np.array(list(axes_local.values()), float).T))))
fig, ax = plt.subplots(1, 1, figsize=(6.5, 6.5))
ax.imshow(sph_rgb, interpolation="nearest", extent=(0, N, N, 0))
c = N / 2
for alpha in (45, 90, 135, 170):
    rho = np.sin(np.radians(alpha) / 2) * N / 2
    ax.add_patch(plt.Circle((c, c), rho, fill=False, color="white", lw=1, ls="--"))
    ax.text(c + rho * np.cos(np.radians(-60)), c - rho * np.sin(np.radians(-60)), f"{alpha}°",
            color="white", fontsize=9)
for (name, _), (s, t) in zip(axes_local.items(), st_axes[:, :2]):
    ax.plot(s * N, (1 - t) * N, "w+", ms=12, mew=2)
    ax.text(s * N + 1.5, (1 - t) * N - 1.5, name, fontsize=10,
            bbox=dict(facecolor="white", alpha=0.8, lw=0, pad=1))
ax.text(c, N + 2.5, "rim: -Z (behind the ball), every rim point", ha="center", va="top", fontsize=9)
ax.set_title("sphere map of the test function")
ax.axis("off")
plt.show()
expected_st = {"+X": (0.5 + 0.5 * np.sin(np.pi / 4), 0.5), "+Y": (0.5, 0.5 + 0.5 * np.sin(np.pi / 4)),
               "+Z": (0.5, 0.5), "-X": (0.5 - 0.5 * np.sin(np.pi / 4), 0.5),
               "-Y": (0.5, 0.5 - 0.5 * np.sin(np.pi / 4))}
sphere_axes_err = max(np.abs(np.array(expected_st[k]) - st_axes[n, :2]).max()
                      for n, k in enumerate(axes_local))
print(f"axes in the sphere map: max |st - expected| {sphere_axes_err:.1e}")

# %% [markdown]
# ## 2. Solid angle per texel
#
# `mapping.cube_texel_solid_angle` integrates `(1 + a^2 + b^2)^(-3/2)` exactly over each
# texel of a face (`a, b` in [-1, 1] on the face plane at distance 1);
# `mapping.sphere_texel_solid_angle` is 16 times the texel's area inside the disk in
# `(s, t)` units, because `d omega = 16 ds dt` for the sphere map (Lambert's equal-area
# azimuthal projection: `rho = sin(alpha/2)` gives `d omega = 4 rho drho dphi`).

# %%
om_cube = mapping.cube_texel_solid_angle(N)          # (6, N, N) sr
om_sph = mapping.sphere_texel_solid_angle(N)         # (N, N) sr, 0 outside the disk
a_c = (2 * (ii + 0.5) / N - 1); b_c = (2 * (jj + 0.5) / N - 1)
om_first_order = (2.0 / N) ** 2 / (1 + a_c ** 2 + b_c ** 2) ** 1.5
full = om_sph > 0
inside = np.isclose(om_sph, 16.0 / N ** 2, rtol=1e-9)   # texels entirely inside the disk
print(f"cube: total {om_cube.sum():.9f} sr (4 pi = {4 * np.pi:.9f}); centre/corner texel "
      f"ratio {om_cube[4].max() / om_cube[4].min():.3f} (3^1.5 = {3 ** 1.5:.3f} as N grows); "
      f"first-order formula max rel. error {np.abs(om_first_order / om_cube[4] - 1).max():.1e}")
print(f"sphere: total {om_sph.sum():.9f} sr; {inside.sum()} of {full.sum()} texels are "
      f"entirely inside the disk, all with 16/N^2 = {16 / N**2:.3e} sr; the {full.sum() - inside.sum()} "
      f"rim texels cut by the circle have less")
fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
h = ax[0].imshow(om_cube[4] * N ** 2 / 4, cmap="viridis"); ax[0].set_title("cube face: solid angle x N²/4")
fig.colorbar(h, ax=ax[0], fraction=0.046)
h = ax[1].imshow(np.where(full, om_sph * N ** 2 / 16, np.nan), cmap="viridis", vmin=0, vmax=1.05)
ax[1].set_title("sphere map: solid angle x N²/16")
fig.colorbar(h, ax=ax[1], fraction=0.046)
for a_ in ax: a_.axis("off")
plt.show()

# %% [markdown]
# ## 3. Resolution against the angle from the centre direction
#
# **Texels per steradian.** On a cube face the density at angle `theta` from the face
# centre is `N^2 / (4 cos^3 theta)`: the corners (`theta = 54.7` degrees) hold
# `3^1.5 = 5.2` times more texels per steradian than the centre. The sphere map holds
# `N^2 / 16` texels per steradian *at every angle*: it is equal-area, and counting the
# texel centres in bands of `alpha` (the angle from its centre direction +Z) measures
# exactly that.
#
# **Texels per radian.** What degrades at the rim is the shape of the texels. A circle
# of radius `rho = sin(alpha/2)` has `dρ/dα = cos(alpha/2)/2`; one texel is `2/N` disk
# units wide, so it spans `4 / (N cos(alpha/2))` radians *radially* (towards -Z) and
# `4 cos(alpha/2) / N` *tangentially*. At the rim the radial extent diverges: a texel
# near the rim is a thin sliver that smears a wide band of directions into one colour.
# We measure both from the directions of neighbouring texel centres on the row through
# the centre (stepping along `s` is radial there, along `t` tangential).

# %%
# Cube: density of every texel of one face (1 / exact solid angle) against theta.
theta_cube = np.degrees(np.arccos(1.0 / np.sqrt(1 + a_c ** 2 + b_c ** 2))).ravel()
dens_cube = (1.0 / om_cube[4]).ravel()
th = np.linspace(0, np.degrees(np.arccos(1 / np.sqrt(3))), 100)
dens_cube_analytic = lambda t: N ** 2 / (4 * np.cos(np.radians(t)) ** 3)

# Sphere: texel centres counted in rings of the disk (4 texels wide), over the ring's
# solid angle (4 times its disk area). Rings rather than bands of alpha: near the rim a
# 10-degree band is thinner than a texel and counting lattice points in it is noise.
rho_c = np.hypot(2 * (ii + 0.5) / N - 1, 2 * (jj + 0.5) / N - 1)    # disk radius of texel centres
ring_edges = np.linspace(0, 1, N // 8 + 1)
counts = np.array([((rho_c >= r0) & (rho_c < r1)).sum() for r0, r1 in zip(ring_edges[:-1], ring_edges[1:])])
ring_sr = 4 * np.pi * (ring_edges[1:] ** 2 - ring_edges[:-1] ** 2)
dens_sph = counts / ring_sr
mid = np.degrees(2 * np.arcsin(np.sqrt(0.5 * (ring_edges[1:] ** 2 + ring_edges[:-1] ** 2))))
alpha_sph = angle_deg(sph_dir, np.array([0.0, 0.0, 1.0]))

# Sphere: the angle between neighbouring texel centres along the horizontal diameter
# t = 1/2 (right half): a step along s is radial there, a step along t tangential.
x_k = (np.arange(N // 2, N - 1) + 0.5) / N
dirs = lambda s, t: to_np(mapping.sphere_map_direction(mi.Point2f(s, t))[0])
radial = angle_deg(dirs(x_k, 0.5), dirs(x_k + 1.0 / N, 0.5))
alpha_r = np.degrees(2 * np.arcsin(2 * (x_k + 0.5 / N) - 1))       # at the step's midpoint
tangential = angle_deg(dirs(x_k, 0.5 - 0.5 / N), dirs(x_k, 0.5 + 0.5 / N))
alpha_t = np.degrees(2 * np.arcsin(np.hypot(2 * x_k - 1, 1.0 / N)))
al = np.linspace(0, 179, 300)
radial_analytic = lambda a: np.degrees(4 / (N * np.cos(np.radians(a) / 2)))
tangential_analytic = lambda a: np.degrees(4 * np.cos(np.radians(a) / 2) / N)
# The outermost ring one texel wide (disk radius 1 - 2/N .. 1) spans alpha from:
ring_alpha0 = np.degrees(2 * np.arcsin(1 - 2.0 / N))

fig, ax = plt.subplots(1, 2, figsize=(12, 4.4))
ax[0].semilogy(theta_cube, dens_cube, ".", ms=2, color="tab:orange", label="cube face: texels (1 / solid angle)")
ax[0].semilogy(th, dens_cube_analytic(th), "-", color="tab:red", lw=1, label="cube: N²/(4 cos³θ)")
ax[0].semilogy(mid, dens_sph, "o", color="tab:blue", label="sphere: texel centres per ring / ring sr")
ax[0].axhline(N ** 2 / 16, color="tab:cyan", lw=1, label="sphere: N²/16")
ax[0].set_xlabel("angle from the face centre (cube) or from +Z (sphere), degrees")
ax[0].set_ylabel("texels per steradian"); ax[0].legend(fontsize=8)
ax[1].semilogy(alpha_r, radial, "o", ms=3, color="tab:blue", label="sphere, radial (measured)")
ax[1].semilogy(al, radial_analytic(al), color="tab:cyan", lw=1, label="4 / (N cos(α/2))")
ax[1].semilogy(alpha_t, tangential, "s", ms=3, color="tab:green", label="sphere, tangential (measured)")
ax[1].semilogy(al, tangential_analytic(al), color="lime", lw=1, label="4 cos(α/2) / N")
ax[1].axhline(np.degrees(2.0 / N), color="tab:red", lw=1, ls="--", label="cube face centre, 2/N")
ax[1].axvspan(ring_alpha0, 180, color="grey", alpha=0.2, label="outermost texel ring")
ax[1].set_xlabel("α, angle from +Z (degrees)"); ax[1].set_ylabel("texel size (degrees)")
ax[1].legend(fontsize=8)
plt.show()

band_err = np.abs(dens_sph / (N ** 2 / 16) - 1)
radial_err = np.abs(radial / radial_analytic(alpha_r) - 1).max()
tangential_err = np.abs(tangential / tangential_analytic(alpha_t) - 1).max()
# The outermost texel of the row (s from 1 - 1/N to the rim s = 1) against the centre
# texel (s from 1/2 to 1/2 + 1/N), both radial, measured through sphere_map_direction.
dir_at = lambda s: to_np(mapping.sphere_map_direction(mi.Point2f(s, 0.5))[0])[0]
rim_span = angle_deg(dir_at(1.0 - 1.0 / N), dir_at(1.0))
centre_span = angle_deg(dir_at(0.5), dir_at(0.5 + 1.0 / N))
rim_over_centre = rim_span / centre_span
rim_over_centre_analytic = (180.0 - ring_alpha0) / np.degrees(4.0 / N)
print("sphere map texels per sr / (N^2/16) per ring of the disk:", np.round(dens_sph / (N ** 2 / 16), 3),
      "at alpha", np.round(mid).astype(int))
print(f"measured vs analytic texel size: radial max rel. error {radial_err:.3f}, "
      f"tangential {tangential_err:.3f}")
print(f"radial texel size: {centre_span:.2f} deg at the centre, {rim_span:.2f} deg for the "
      f"outermost texel (alpha {ring_alpha0:.1f}..180 deg): {rim_over_centre:.2f} x "
      f"(analytic {rim_over_centre_analytic:.2f}, about sqrt(N) = {np.sqrt(N):.1f})")

# %% [markdown]
# ## 4. Round trips through a real HDRI
#
# The HDRI (Poly Haven "courtyard", 1024 x 512, `mirrorenv/data/hdri/`) is converted
# with `mirrorenv.tools.convert` (every destination texel a box-filtered average of
# `SAMPLES^2` bilinear lookups) to a cube map of `N = H/2` and a sphere map of `N = H`
# (the module's defaults: the same angular resolution at each map's best-sampled point)
# and back to a lat-long map of the original size. A third round trip, lat-long ->
# lat-long, is the baseline: the blur of resampling twice, with no change of form.
#
# The error is measured as displayed (sRGB of the radiance clipped to [0, 1]): the sun's
# few texels would dominate a linear error. It is averaged, weighted by solid angle, in
# bands of the angle `alpha` from the sphere map's centre direction +Z.

# %%
env = np.maximum(mirrorenv.read_image(mirrorenv.data.hdri(HDRI)), 0.0)       # (H, 2H, 3), tiny negatives clamped
H = env.shape[0]
conv = lambda x, a, b, **kw: convert.convert(x, a, b, samples=SAMPLES, progress=False, **kw)
cube = conv(env, "latlong", "cube")
sphere = conv(env, "latlong", "sphere")
back = {"lat-long (baseline)": conv(conv(env, "latlong", "latlong"), "latlong", "latlong", size=H),
        "cube": conv(cube, "cube", "latlong", size=H),
        "sphere": conv(sphere, "sphere", "latlong", size=H)}
print(f"lat-long {env.shape} -> cube {cube.shape}, sphere {sphere.shape} -> lat-long {back['cube'].shape}")

# Direction and solid angle of every lat-long texel (envmap's convention).
u = (np.arange(2 * H) + 0.5) / (2 * H)
v = np.arange(H) / (H - 1)
U, V = np.meshgrid(u, v)
dz = -np.cos(2 * np.pi * U) * np.sin(np.pi * V)
alpha_ll = np.degrees(np.arccos(np.clip(dz, -1, 1)))
sa_ll = mapping.latlong_texel_solid_angle(H, 2 * H)
shown = lambda x: linear_to_srgb(x)
err = {k: np.abs(shown(b) - shown(env)).mean(-1) for k, b in back.items()}
edges_ll = np.arange(0, 181, 10)
def banded(e):
    return np.array([(e * sa_ll)[m].sum() / sa_ll[m].sum()
                     for m in ((alpha_ll >= a0) & (alpha_ll < a1)
                               for a0, a1 in zip(edges_ll[:-1], edges_ll[1:]))])
err_band = {k: banded(e) for k, e in err.items()}
mid_ll = 0.5 * (edges_ll[:-1] + edges_ll[1:])

fig, ax = plt.subplots(2, 2, figsize=(12, 7.2))
ax[0, 0].imshow(shown(env)); ax[0, 0].set_title("original (lat-long, centre +Z)")
for a_, k in zip((ax[0, 1], ax[1, 0]), ("cube", "sphere")):
    h = a_.imshow(err[k], cmap="inferno", vmin=0, vmax=0.25)
    fig.colorbar(h, ax=a_, fraction=0.046, pad=0.02, label="|sRGB error|")
    a_.contour(alpha_ll, levels=[150], colors="cyan", linewidths=0.7)
    a_.set_title(f"|error| after lat-long -> {k} -> lat-long (cyan: alpha = 150°)")
for a_ in (ax[0, 0], ax[0, 1], ax[1, 0]): a_.axis("off")
for k, e in err_band.items():
    ax[1, 1].plot(mid_ll, e, "o-", label=k)
ax[1, 1].set_xlabel("α, angle from the sphere map's centre +Z (degrees)")
ax[1, 1].set_ylabel("mean |sRGB error|"); ax[1, 1].legend(fontsize=8)
plt.tight_layout(); plt.show()

def ratio(k, lo, hi):
    m = (alpha_ll >= lo) & (alpha_ll < hi)
    return (err[k] * sa_ll)[m].sum() / (err["cube"] * sa_ll)[m].sum()
ratio_centre = ratio("sphere", 0, 90)      # the front hemisphere
ratio_rim = ratio("sphere", 150, 180)      # the last 30 degrees before -Z
cube_over_baseline = (err["cube"] * sa_ll).sum() / (err["lat-long (baseline)"] * sa_ll).sum()
print("mean |sRGB error| per 10-degree band of alpha:")
for k, e in err_band.items():
    print(f"  {k:20s}", np.round(e, 4))
print(f"sphere / cube error: {ratio_centre:.2f} for alpha < 90, {ratio_rim:.2f} for alpha > 150; "
      f"cube / baseline over the sphere: {cube_over_baseline:.2f}")

# %% [markdown]
# ## Conclusions
#
# Computed above; the assertions fail if the mappings or the conversions change what
# these numbers mean.

# %%
# The cube indexing is OpenGL's table, and the cross layout is seamless: across a seam
# the step is that between a face's last two texels (the two half-texels either side
# of the edge; 10 % for the first-order difference), where a wrong orientation of
# any face would jump by tens of degrees.
assert table_face_ok and table_uv_err < 1e-5 and texel_face_ok and texel_uv_err < 1e-5
assert max(seam_step) < 1.1 * edge_step
# The sphere map puts +Z at the centre and the axes at radius sin(45 deg).
assert sphere_axes_err < 1e-5
# Solid angles: both maps cover 4 pi; a cube face's corner texels are about 3^1.5
# times smaller than its centre texels (the exact ratio approaches it as N grows);
# every sphere texel entirely inside the disk has the same solid angle 16/N^2.
assert abs(om_cube.sum() - 4 * np.pi) < 1e-9 and abs(om_sph.sum() - 4 * np.pi) < 1e-9
assert abs(om_cube[4].max() / om_cube[4].min() / 3 ** 1.5 - 1) < 0.1
assert np.allclose(om_sph[inside], 16.0 / N ** 2, rtol=1e-9) and inside.sum() > 0.9 * full.sum()
# Texels per steradian: constant N^2/16 for the sphere map at every angle (counting
# texel centres per ring 4 texels wide: the count of lattice points in a ring is off
# by up to about its perimeter / area in texels: under 10 % here), while the cube's density
# follows N^2 / (4 cos^3 theta) (the formula is first order in the texel size: 1/N).
assert band_err.max() < 0.1
assert np.allclose(dens_cube, dens_cube_analytic(theta_cube), rtol=1.0 / N)
# Texels per radian: the measured sizes follow 4/(N cos(alpha/2)) and 4 cos(alpha/2)/N
# (within a few %: a neighbour step is a finite difference of a curved mapping), and
# the outermost texel spans about sqrt(N) times the radial extent of a centre texel
# (the analytic ratio within 1 %).
assert radial_err < 0.05 and tangential_err < 0.05
assert abs(rim_over_centre / rim_over_centre_analytic - 1) < 0.01 and rim_over_centre > 5
# Round trips: at the front the sphere map loses no more than the cube map (within
# 50 %); in the last 30 degrees before -Z it loses more than twice as much: the
# sphere map's resolution collapses at its rim, the cube map's does not.
assert ratio_centre < 1.5
assert ratio_rim > 2.0
# The cube round trip loses little more than resampling twice without a change of
# form (within 50 %, over the whole sphere): its resolution holds everywhere.
assert cube_over_baseline < 1.5
print(f"1. Cube indexing = OpenGL's table; the cross's seams step {max(seam_step):.2f} deg, "
      f"as a face's edge texels ({edge_step:.2f} deg).")
print(f"2. Cube texel solid angle varies {om_cube[4].max() / om_cube[4].min():.2f} x over a face; "
      f"the sphere map is equal-area ({16 / N**2:.2e} sr per texel).")
print(f"3. Sphere map: {N**2 / 16:.0f} texels/sr at every angle, but its radial texel size "
      f"grows from {centre_span:.2f} deg at the centre to {rim_span:.1f} deg for the outermost "
      f"ring ({rim_over_centre:.1f} x).")
print(f"4. HDRI round trip error, sphere / cube: {ratio_centre:.2f} at the front, {ratio_rim:.2f} "
      f"near -Z; the cube's is {cube_over_baseline:.2f} x that of resampling twice.")
