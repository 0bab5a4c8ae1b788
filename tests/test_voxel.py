"""Voxel pore-morphology reference (granpore.voxel): voxelisation and region against exact
volumes (default run, no PoreSpy needed), and PoreSpy's drainage/imbibition on images whose
answer is known in closed form (slow: PoreSpy is the optional `voxel` extra and compiles its
kernels on first use)."""

import numpy as np
import pytest

from granpore.network import build_network
from granpore.network.testing import rsa_packing
from granpore.voxel import (
    VoxelError,
    VoxelImage,
    entry_pc,
    network_region,
    pc_at_saturation,
    pc_levels,
    voxel_curves,
    voxel_drainage,
    voxel_imbibition,
    voxelize,
)

GAMMA = 0.072
H = 1e-5           # voxel edge [m]


@pytest.fixture(scope="module")
def rsa():
    """Non-overlapping spheres fully inside a walled box: void = 1 - sum V / V_box exactly."""
    p = rsa_packing(120, 1.0, 12.0, seed=5, periodic=(False, False, False))
    return p, build_network(p)


def test_voxel_porosity_and_region_void_match_exact_volumes(rsa):
    p, net = rsa
    exact = 1.0 - p.radii.size * 4.0 / 3.0 * np.pi / 12.0 ** 3
    img = voxelize(p, 16)
    assert img.void.shape == (98, 98, 96)          # 12 / (2/16) = 96 per axis + 2 wall layers
    assert not img.void[[0, -1]].any() and not img.void[:, [0, -1]].any()
    assert img.porosity() == pytest.approx(exact, abs=0.004)
    region = network_region(img, net, p)
    # internal units tile their region: its void voxels carry the network's internal void
    vox = float((img.void & region).sum()) * img.voxel_size ** 3
    assert vox == pytest.approx(float(net.pore_volume[net.pore_internal].sum()), rel=0.01)
    # and the region is the union of the internal tetrahedra: their total volume
    ids = net.pore_spheres[net.pore_internal]
    X = p.positions[ids]
    tet = np.abs(np.einsum("ij,ij->i", X[:, 1] - X[:, 0],
                           np.cross(X[:, 2] - X[:, 0], X[:, 3] - X[:, 0]))) / 6.0
    assert float(region.sum()) * img.voxel_size ** 3 == pytest.approx(tet.sum(), rel=0.01)
    # per unit: each voxel in one unit, each unit's voxels carry its own void
    lab = network_region(img, net, p, labels=True)
    np.testing.assert_array_equal(lab >= 0, region)
    assert set(np.unique(lab[region])) <= set(np.flatnonzero(net.pore_internal))
    per = np.bincount(lab[img.void & region], minlength=net.n_pores) * img.voxel_size ** 3
    big = net.pore_internal & (net.pore_volume > 300 * img.voxel_size ** 3)
    rel = np.abs(per[big] / net.pore_volume[big] - 1.0)
    assert big.sum() > 100 and np.median(rel) < 0.03


def test_bad_input_names_the_field(rsa):
    p, _ = rsa
    with pytest.raises(VoxelError, match="resolution"):
        voxelize(p, 0.5)
    per = rsa_packing(10, 1.0, 8.0, seed=1)
    with pytest.raises(VoxelError, match="periodic"):
        voxelize(per, 10)
    img = voxelize(p, 4)
    with pytest.raises(VoxelError, match="conn"):
        voxel_drainage(img, GAMMA, conn="faces")
    with pytest.raises(VoxelError, match="gamma"):
        voxel_imbibition(img, None, gamma=-1.0)


def _column(nz=64, r_tube=5.0, r_body=11.0, z_body=32.0, top_open=True, bypass=False):
    """A z column: a tube of radius r_tube (voxels) from the bottom face to a spherical body
    of radius r_body, and (top_open) on to the top face; bypass: a second straight tube of
    radius r_tube from bottom to top, apart from the first. Returns the image and masks."""
    nx = int(2 * r_body + 8) + (int(2 * r_tube + 6) if bypass else 0)
    ny = int(2 * r_body + 8)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    cx, cy = (2 * r_body + 8) / 2.0, ny / 2.0
    rho2 = (i - cx) ** 2 + (j - cy) ** 2
    body = rho2 + (k - z_body) ** 2 <= r_body ** 2
    tube = (rho2 <= r_tube ** 2) & ((k <= z_body) | top_open)
    other = np.zeros_like(body)
    if bypass:
        bx = 2 * r_body + 8 + r_tube + 2
        other = (i - bx) ** 2 + (j - cy) ** 2 <= r_tube ** 2
    void = body | tube | other
    void[[0, -1]] = False
    void[:, [0, -1]] = False
    return VoxelImage(void, H, np.zeros(3), resolution=20.0), body, tube, other


@pytest.mark.slow
def test_tube_and_body_thresholds_are_2gamma_over_r():
    """Haines in drainage (the tube's radius), the body's radius in imbibition: a ball of
    radius r passes a tube of radius r; the voxel distance of the axis lies in (r, r + 1]."""
    pytest.importorskip("porespy")
    rt, rb = 5.0, 11.0
    img, body, tube, _ = _column(r_tube=rt, r_body=rb)
    q = 1.05
    dr = voxel_drainage(img, GAMMA, q)
    p_entry = entry_pc(dr.pc, dr.saturation)
    assert 2 * GAMMA / ((rt + 1) * H) <= p_entry <= q * 2 * GAMMA / (rt * H)
    # the body drains with the tube: most of the void goes at the entry level
    assert pc_at_saturation(dr.pc, dr.saturation, 0.5, "drainage") == p_entry
    # left: only the wedge water where the tube meets the body, cut off (trapped) when the
    # tube drains
    assert 0.0 < dr.s_r < 0.05
    assert dr.trapped.sum() == dr.water.sum() == pytest.approx(dr.s_r * img.void.sum())
    assert not (dr.water & ~body & (np.indices(img.shape)[2] < 32 - 11)).any()
    im = voxel_imbibition(img, dr, GAMMA, q)
    p_body = pc_at_saturation(im.pc, im.saturation, 0.5, "imbibition")
    assert (body.sum() / img.void.sum()) > 0.5      # the body holds most of the void
    assert 2 * GAMMA / ((rb + 1) * H) / q <= p_body <= 2 * GAMMA / (rb * H)
    assert im.s_max == pytest.approx(1.0)
    # one Pc grid for both processes, shared at every resolution in the resolved range
    lv = pc_levels(img, GAMMA, q)
    np.testing.assert_allclose(np.sort(dr.pc), lv)
    np.testing.assert_allclose(im.pc, lv[::-1])
    anchor = 2 * GAMMA / (img.resolution * H)
    k = np.log(lv[lv < 2 * GAMMA / (3 * H)] / anchor) / np.log(q)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


@pytest.mark.slow
def test_dead_end_body_traps_its_air_and_every_void_voxel_counts_once():
    """Primary imbibition: the branch that reaches only the water face (tube + body) keeps
    its air (trapped: no path to the air outlet); the bypass tube fills. S_max = bypass void
    / all void exactly, and water + trapped air = every void voxel."""
    pytest.importorskip("porespy")
    img, body, tube, other = _column(top_open=False, bypass=True)
    im = voxel_imbibition(img, None, GAMMA, 1.05)
    assert im.process == "primary_imbibition" and im.s_initial == 0.0
    n = img.void.sum()
    assert im.s_max == pytest.approx(other.sum() / n, abs=1e-12)
    assert not (im.water & im.trapped).any()
    assert (im.water | im.trapped).sum() == n
    assert im.trapped[body].all()


@pytest.mark.slow
def test_tiny_packing_end_to_end(rsa, tmp_path):
    pytest.importorskip("porespy")
    p, net = rsa
    dr, im, img = voxel_curves(p, 8, net, gamma=GAMMA)
    counted = img.counted()
    n = counted.sum()
    assert dr.stats["n_counted_voxels"] == n
    # drainage ends with only trapped water; main imbibition starts from exactly that water
    assert dr.s_r == pytest.approx((dr.water & counted).sum() / n, abs=1e-12)
    assert dr.s_r == pytest.approx((dr.trapped & counted).sum() / n, abs=1e-12)
    assert im.s_initial == pytest.approx(dr.s_r, abs=1e-12)
    # imbibition ends with every void voxel water or trapped air, counted once
    assert im.s_max == pytest.approx(1.0 - (im.trapped & counted).sum() / n, abs=1e-12)
    assert np.all(np.diff(dr.saturation) <= 0) and np.all(np.diff(im.saturation) >= 0)
    assert np.all(np.diff(dr.pc) > 0) and np.all(np.diff(im.pc) < 0)
    # the largest ball anywhere in the void bounds the entry pressure from below
    assert entry_pc(dr.pc, dr.saturation) >= 2 * GAMMA / (img.voxel_size * 0.5 * img.shape[0])
    path = dr.to_csv(tmp_path / "dr.csv")
    assert path.read_text().startswith("pc_pa,saturation\n")
    assert len(dr.to_frame()) == len(dr)
