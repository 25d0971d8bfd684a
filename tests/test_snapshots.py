"""Fig. 5-style snapshots of a real run: frames nearest to the asked times, colours from the dumps."""
import math

import numpy as np
import pytest

from conftest import INPUTS

from lammps_plugin.postprocess import snapshots


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from lammps_plugin.runner import run_deck

    out = tmp_path_factory.mktemp("snap") / "run"
    run_deck(INPUTS / "impact.lmp", {"charged": 1, "kappa_p": 1, "tmax": 2e-5, "gap0": 1e-6, "dump_every": 2000},
             out, progress=False)
    return out


def test_frames_and_colours(run):
    s = snapshots.Snapshots(run)
    assert [f[0] for f in s.frames] == [0, 2000, 4000, 6000, 8000]
    assert s.nearest(1.1e-5)[0] == 4000                         # 4000 * 2.5e-9 s = 1e-5 s
    step, cols, rows = s.nearest(0.0)
    sigma, _, _ = s.colours(step, cols, rows, "charge")
    q = rows[:, cols.index("q")]
    np.testing.assert_allclose(sigma, q / (4 * math.pi * (10e-6) ** 2 * 5e-6), rtol=1e-12)
    labels, _, _ = s.colours(step, cols, rows, "fragment")
    assert len(set(labels)) == 1                               # launched whole
    labels, _, _ = s.colours(*s.nearest(2e-5), "fragment")
    assert len(set(labels)) > 1                                # broken 16 us after the impact


def test_png_and_gif(run, tmp_path):
    png = snapshots.render(run, [0.0, 2e-5], "charge", tmp_path / "s.png")
    assert png.stat().st_size > 5000
    gif = snapshots.animate(run, "fragment", tmp_path / "s.gif")
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_a_neutral_run_has_zero_charges(tmp_path):
    from lammps_plugin.runner import run_deck

    run_deck(INPUTS / "impact.lmp", {"charged": 0, "tmax": 2e-6, "dump_every": 400}, tmp_path / "n", progress=False)
    s = snapshots.Snapshots(tmp_path / "n")
    assert np.all(s.colours(*s.frames[0], "charge")[0] == 0.0)   # q column present, all zero


def test_total_density_is_the_bem_solution_of_the_frame(tmp_path):
    """--color total re-solves the BEM at the frame's positions: each particle's total density
    integrates to its free charge / kappa_0 (Eq. 12), and polarization (kappa_p = 10) makes it
    non-uniform over a particle; rendered as the paper's Fig. 5."""
    from lammps_plugin.runner import run_deck

    run_deck(INPUTS / "impact.lmp", {"charged": 1, "kappa_p": 10, "npatch": 72, "tmax": 1e-7, "dump_every": 40},
             tmp_path / "k10", progress=False)
    s = snapshots.Snapshots(tmp_path / "k10")
    step, cols, rows = s.frames[0]
    nodes, sigma = s.total_density(cols, rows)
    a = rows[:, cols.index("radius")] - 0.3e-6
    assert nodes.shape == (50, 72, 3)
    assert np.allclose(np.linalg.norm(nodes - rows[:, None, 2:5], axis=2), a[:, None], rtol=1e-12)
    sigma_f = rows[:, cols.index("q")] / (4 * math.pi * a**2 * 5e-6)
    np.testing.assert_allclose(_area_mean(sigma, 72), sigma_f, rtol=1e-9, atol=1e-12)   # Eq. 12, kappa_0 = 1
    assert np.all(sigma.max(axis=1) - sigma.min(axis=1) > 0.01)            # polarized: not uniform
    png = snapshots.render(tmp_path / "k10", [0.0], "total", tmp_path / "t.png")
    assert png.stat().st_size > 5000


def _area_mean(sigma, npatch):
    from lammps_plugin.bem.mesh import degree_from_n_patches, sphere_grid

    w = sphere_grid(degree_from_n_patches(npatch)).weights
    return sigma @ w / w.sum()
