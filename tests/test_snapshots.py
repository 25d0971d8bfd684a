"""Fig. 5-style snapshots of a real run: frames nearest to the asked times, colours from the dumps."""
import math

import numpy as np
import pytest

from conftest import INPUTS

from lammps_plugin.bem import BEMResolutionWarning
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


# ---------------------------------------------------------------------------------------
# what the images show, read back from the files: pixel size = figsize x dpi, and the hues of
# the saturated pixels (particles and colour bar; axes, panes, the grey wall and text are not
# saturated).  Depth shading and antialiasing change saturation and value, not hue.

TAB_BLUE = 0.568      # hue of tab20's first colour (fragment 0), #1f77b4
BLUE = (0.55, 0.70)   # coolwarm's negative half (hues 0.645 -> 0.60)
RED = (0.92, 0.10)    # coolwarm's positive half (hues 0.967 -> 0.06, through 0)
NOT_COOLWARM = (0.12, 0.50)   # yellow to cyan: no blend of coolwarm's colours, grey and white


def _hsv(img):
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(np.clip(img[..., :3], 0, 1))
    return hsv, (hsv[..., 1] > 0.3) & (hsv[..., 2] > 0.25)


def _in(h, band):
    lo, hi = band
    return (h >= lo) & (h <= hi) if lo < hi else (h >= lo) | (h <= hi)


def _panels(img, n):
    """(hues of the saturated pixels of each of the n panels, colour-bar columns): the colour
    bar is the rightmost band of columns saturated over > 30 % of the height; the panels share
    the width left of it equally (subplots side by side)."""
    hsv, sat = _hsv(img)
    cols = np.flatnonzero(sat.sum(axis=0) > 0.3 * img.shape[0])
    assert cols.size, "no colour bar"
    right = cols[-1]
    left = right
    while left - 1 in set(cols):
        left -= 1
    edges = np.linspace(0, left, n + 1).astype(int)
    return [hsv[:, a:b, 0][sat[:, a:b]] for a, b in zip(edges, edges[1:])], (left, right)


def _hue_bins(h, share):
    """Number of the 24 hue bins that hold at least ``share`` of the hues h."""
    hist, _ = np.histogram(h, bins=24, range=(0, 1))
    return int((hist >= share * len(h)).sum())


def test_png_shows_both_panels_in_charge_colours(run, tmp_path):
    """Two panels (t = 0, 2e-5 s) at 110 dpi: 8.0 x 3.8 in = 880 x 418 px; each panel shows the
    agglomerate's particles of both signs (Eq. 23 gives sigma_f/sigma0 from -9.7 to 6.2 here)
    in coolwarm's blue and red only; the colour bar runs from blue (bottom) to red (top)."""
    import matplotlib.image as mpimg

    s = snapshots.Snapshots(run)
    sigma = s.colours(*s.nearest(0.0), "charge")[0]
    assert (sigma < -1).sum() >= 5 and (sigma > 1).sum() >= 5          # strongly coloured, both signs
    img = mpimg.imread(snapshots.render(run, [0.0, 2e-5], "charge", tmp_path / "s.png"))
    assert img.shape[:2] == (round(3.8 * 110), round((3.6 * 2 + 0.8) * 110))
    assert img[..., :3].std() > 0.05                                   # not blank
    panels, (cb_left, cb_right) = _panels(img, 2)
    for h in panels:
        assert len(h) > 2000                                           # particles drawn (~9000 px)
        blue, red = _in(h, BLUE).mean(), _in(h, RED).mean()
        assert blue > 0.1 and red > 0.1, (blue, red)
        assert _in(h, NOT_COOLWARM).mean() < 0.01                       # coolwarm only
    hsv, sat = _hsv(img)
    bar = hsv[:, (cb_left + cb_right) // 2]
    rows = np.flatnonzero(sat[:, (cb_left + cb_right) // 2])
    assert _in(bar[rows[:3], 0], RED).all() and _in(bar[rows[-3:], 0], BLUE).all()


def test_png_fragment_colours_follow_the_fragments(run, tmp_path):
    """Fragment colours: at t = 0 the agglomerate is one fragment, so its panel shows a single
    hue, tab20's first; 16 us after the impact it has broken and the panel shows several."""
    import matplotlib.image as mpimg

    img = mpimg.imread(snapshots.render(run, [0.0, 2e-5], "fragment", tmp_path / "f.png"))
    assert img.shape[:2] == (418, 880)
    (whole, broken), _ = _panels(img, 2)
    assert len(whole) > 2000 and len(broken) > 2000
    assert (np.abs(whole - TAB_BLUE) < 0.03).mean() > 0.99
    assert _hue_bins(whole, 0.01) == 1 and _hue_bins(broken, 0.01) >= 2


def test_drawn_collection_holds_the_dump_values(run):
    """The scatter of a panel, before saving: one marker per particle at its dumped position
    [um], coloured by the values colours() computes (charge: sigma_f/sigma0 on coolwarm's
    -3..3; fragment: the labels on tab20's 0..19), and the wall plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = snapshots.Snapshots(run)
    for t, mode, cmap, lims in ((0.0, "charge", "coolwarm", (-3, 3)), (2e-5, "fragment", "tab20", (0, 19))):
        step, cols, rows = frame = s.nearest(t)
        fig = plt.figure()
        try:
            ax = fig.add_subplot(projection="3d")
            sc, _ = s.draw(ax, frame, mode, s.extent([frame]))
            values = s.colours(step, cols, rows, mode)[0]
            np.testing.assert_array_equal(np.asarray(sc.get_array()), values)
            assert sc.get_cmap().name == cmap and (sc.norm.vmin, sc.norm.vmax) == lims
            xyz = np.column_stack([np.asarray(c, float) for c in sc._offsets3d])
            np.testing.assert_allclose(xyz, rows[:, [cols.index(k) for k in "xyz"]] * 1e6, rtol=1e-12)
            assert len(ax.collections) == 2                              # particles + wall plane
        finally:
            plt.close(fig)


def test_gif_has_every_frame(run, tmp_path):
    """One GIF frame per dumped frame (5), 4.6 x 4.4 in at 100 dpi; the first shows the whole
    agglomerate in one fragment colour, the last its fragments in several."""
    from PIL import Image

    s = snapshots.Snapshots(run)
    gif = snapshots.animate(run, "fragment", tmp_path / "s.gif")
    with Image.open(gif) as g:
        assert g.format == "GIF" and g.size == (460, 440) and g.n_frames == len(s.frames) == 5
        g.seek(0)
        first = np.asarray(g.convert("RGB"), dtype=float) / 255
        g.seek(g.n_frames - 1)
        last = np.asarray(g.convert("RGB"), dtype=float) / 255
    (h0, sat0), (h1, sat1) = _hsv(first), _hsv(last)
    h0, h1 = h0[..., 0][sat0], h1[..., 0][sat1]
    assert len(h0) > 2000 and (np.abs(h0 - TAB_BLUE) < 0.03).mean() > 0.99
    assert _hue_bins(h1, 0.01) >= 2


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

    # 72 nodes (fast) do not resolve the packing's closest gap: the run warns (the re-solve for
    # the picture does not: render silences it, it concerns forces)
    with pytest.warns(BEMResolutionWarning, match=r"0\.0599 radii apart.*n_patches = 72"):
        run_deck(INPUTS / "impact.lmp", {"charged": 1, "kappa_p": 10, "npatch": 72, "tmax": 1e-7,
                                        "dump_every": 40}, tmp_path / "k10", progress=False)
    s = snapshots.Snapshots(tmp_path / "k10")
    step, cols, rows = s.frames[0]
    with pytest.warns(BEMResolutionWarning, match=r"n_patches = 72"):
        nodes, sigma = s.total_density(cols, rows)
    a = rows[:, cols.index("radius")] - 0.3e-6
    assert nodes.shape == (50, 72, 3)
    assert np.allclose(np.linalg.norm(nodes - rows[:, None, 2:5], axis=2), a[:, None], rtol=1e-12)
    sigma_f = rows[:, cols.index("q")] / (4 * math.pi * a**2 * 5e-6)
    np.testing.assert_allclose(_area_mean(sigma, 72), sigma_f, rtol=1e-9, atol=1e-12)   # Eq. 12, kappa_0 = 1
    assert np.all(sigma.max(axis=1) - sigma.min(axis=1) > 0.01)            # polarized: not uniform
    import matplotlib.image as mpimg

    img = mpimg.imread(snapshots.render(tmp_path / "k10", [0.0], "total", tmp_path / "t.png"))
    assert img.shape[:2] == (418, round((3.6 + 0.8) * 110))              # one panel, 110 dpi
    (h,), _ = _panels(img, 1)
    assert len(h) > 2000                                                 # the surface nodes drawn
    blue, red = _in(h, BLUE).mean(), _in(h, RED).mean()
    assert blue > 0.1 and red > 0.1, (blue, red)                         # sigma of both signs
    assert _in(h, NOT_COOLWARM).mean() < 0.01    # (small dots overlap: red-blue blends, purple)


def _area_mean(sigma, npatch):
    from lammps_plugin.bem.mesh import degree_from_n_patches, sphere_grid

    w = sphere_grid(degree_from_n_patches(npatch)).weights
    return sigma @ w / w.sum()
