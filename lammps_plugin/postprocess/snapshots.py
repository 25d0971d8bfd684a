"""Snapshots of an impact run (the paper's Fig. 5): the particles at chosen times, with the wall.

    python analysis/snapshots.py RUN_FOLDER [--times 0 1e-4 5e-3] [--color charge|total|fragment]
                                 [--out snapshots.png] [--gif run.gif]

Reads ``atoms.dump`` (positions, radii, charges) and ``contacts.dump`` (the contact list, for
fragments) of one run folder; for each requested time [s] the nearest dumped frame is drawn
in 3D, spheres at their collision radius r_pc, the wall z = 0 as a grey plane.  Colour:
``charge`` = the free surface charge density of each particle, sigma_f/sigma0 = q/(4 pi r_p^2
sigma0) (Eq. 23's variable); ``total`` = the paper's Fig. 5 colouring: the total (free + bound)
surface charge density sigma/sigma0 of the BEM solution, re-solved at that frame's positions
with the run's kappa_p, kappa_0, npatch and gmres_tol (~0.1-0.3 s a frame), drawn at every
surface node of every particle; ``fragment`` = one colour per fragment (LAMMPS's contact list,
as clusters.py).
``--gif`` writes every dumped frame as an animated GIF (matplotlib + Pillow).

The folder is checked first (lammps_plugin.postprocess.runfolder), and so are the options: a
time outside the run, an unknown colour, an output that cannot be written end in one ``error:``
line before anything is drawn.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import runfolder


def atom_frames(path: Path):
    """Yield (step, columns, rows sorted by id) of a LAMMPS text dump, checked first
    (runfolder.scan_dump: per-atom dumps have the layout of the local dumps)."""
    scan = runfolder.scan_dump(path)
    idcol = scan.columns.index("id") if "id" in scan.columns else None
    for step, cols, rows in scan.frames():
        yield step, cols, rows[np.argsort(rows[:, idcol], kind="stable")] if idcol is not None else rows


class Snapshots:
    """Frames of one run folder, nearest to requested times, with their colours.  The folder is
    checked first (runfolder.load_run; contacts.dump only where it exists: it is needed for
    ``fragment`` colours alone)."""

    def __init__(self, run_dir):
        self.run = Path(run_dir)
        self.folder = runfolder.load_run(self.run, need_contacts=False)
        s = self.folder.summary
        v = s["variables"]
        self.variables = v
        self.dt = float(s["dt_s"])
        try:
            self.dbl, self.sigma0 = float(v.get("dbl", 0.3e-6)), float(v.get("sigma0", 5e-6))
        except (TypeError, ValueError):
            raise runfolder.AnalysisError(self.run / "summary.json", "variable dbl or sigma0 is not a number",
                                          "the run's summary is damaged: run the run again") from None
        self.frames = list(atom_frames(self.folder.atoms.path))
        self.ids = self.folder.ids
        self._contacts = None

    def times(self) -> np.ndarray:
        """Time of each dumped frame [s] (step x dt)."""
        return np.array([step for step, _, _ in self.frames], dtype=float) * self.dt

    def check_times(self, times, option="--times"):
        """Refuse times [s] outside the run: negative, not finite, or after its last frame by
        more than half a frame interval (the nearest frame would not be near)."""
        t = self.times()
        half = 0.5 * float(np.diff(t).min()) if len(t) > 1 else 0.0
        for x in times:
            if not (isinstance(x, (int, float)) and math.isfinite(x)):
                raise runfolder.AnalysisError(option, f"{x!r} is not a finite time", "give times in seconds")
            if x < t[0] - half:
                raise runfolder.AnalysisError(option, f"{x:g} s is before the run's first frame ({t[0]:g} s)",
                                              f"allowed: {t[0]:g} to {t[-1]:g} s")
            if x > t[-1] + half:
                raise runfolder.AnalysisError(option, f"{x:g} s is after the run's last frame ({t[-1]:g} s)",
                                              f"allowed: {t[0]:g} to {t[-1]:g} s")

    def default_times(self) -> list[float]:
        """0, 1e-4 and 1e-3 s where the run reaches them, and its last frame."""
        t = self.times()
        out = [x for x in (t[0], 1e-4, 1e-3) if x <= t[-1]]
        if abs(out[-1] - t[-1]) > 1e-12:
            out.append(float(t[-1]))
        return out

    def nearest(self, t: float):
        k = int(np.argmin([abs(step * self.dt - t) for step, _, _ in self.frames]))
        return self.frames[k]

    def colours(self, step, cols, rows, mode):
        if mode == "charge":
            if "q" not in cols:
                raise runfolder.AnalysisError(self.folder.atoms.path, "has no q column",
                                              "--color charge needs charges; use --color fragment")
            a = rows[:, cols.index("radius")] - self.dbl          # each particle's own surface r_p,i
            sigma = rows[:, cols.index("q")] / (4 * math.pi * a**2 * self.sigma0)
            return sigma, "coolwarm", r"$\sigma_f/\sigma_0$"
        from . import clusters

        if self._contacts is None:
            if self.folder.contacts is None:
                raise runfolder.AnalysisError(self.run / "contacts.dump", "no such file",
                                              "--color fragment needs the run's contact list; use --color charge")
            self._contacts = {st: (c, r) for st, c, r in self.folder.contacts.frames()}
        c, r = self._contacts[step]
        ids = np.asarray(rows[:, cols.index("id")], dtype=np.int64)      # rows sorted by id
        b = clusters.bond_indices(c, r, ids, f"{self.folder.contacts.path} (step {step})")
        _, labels = clusters.components(b, len(rows))
        return labels.astype(float), "tab20", "fragment"

    def total_density_possible(self):
        """Refuse --color total for a neutral run before any work."""
        _, cols, _ = self.frames[0]
        if str(self.variables.get("charged", "0")) in ("0", "0.0") or "q" not in cols:
            raise runfolder.AnalysisError("--color total", "the run is neutral (charged 0, or no q column in "
                                          "atoms.dump)", "--color total needs a charged run; use --color charge "
                                          "or fragment")

    def total_density(self, cols, rows):
        """Surface nodes (N, n, 3) [m] and sigma/sigma0 (N, n) of the total (free + bound) charge
        density of the BEM solution at this frame's positions (the run's own settings)."""
        from .. import bem

        v = self.variables
        self.total_density_possible()
        x = rows[:, [cols.index(k) for k in ("x", "y", "z")]]
        a = rows[:, cols.index("radius")] - self.dbl
        res = bem.solve(x, a, rows[:, cols.index("q")], float(v.get("kappa_p", 10.0)), float(v.get("kappa_0", 1.0)),
                        n_patches=int(float(v.get("npatch", 392))), tol=float(v.get("gmres_tol", 1e-4)))
        return res.patch_centers, res.sigma / self.sigma0

    def draw(self, ax, frame, mode, lim):
        step, cols, rows = frame
        x, y, z = (rows[:, cols.index(k)] for k in ("x", "y", "z"))
        r = rows[:, cols.index("radius")]
        if mode == "total":
            import warnings

            with warnings.catch_warnings():   # the resolution warning concerns forces, not this picture
                warnings.simplefilter("ignore")
                nodes, sigma = self.total_density(cols, rows)
            p = nodes.reshape(-1, 3) * 1e6
            sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=sigma.ravel(), cmap="coolwarm", vmin=-3, vmax=3,
                            s=max(0.5, 3e3 * (r.mean() / lim) ** 2 / np.sqrt(nodes.shape[1])), depthshade=True,
                            linewidths=0)
            label = r"$\sigma/\sigma_0$ (free + bound)"
        else:
            values, cmap, label = self.colours(step, cols, rows, mode)
            kw = dict(vmin=-3, vmax=3) if mode == "charge" else dict(vmin=0, vmax=19)
            size = (r / lim) ** 2 * 2.5e4        # marker area ~ projected sphere at this zoom
            sc = ax.scatter(x * 1e6, y * 1e6, z * 1e6, c=values, cmap=cmap, s=size, depthshade=True,
                            edgecolors="k", linewidths=0.2, **kw)
        g = np.linspace(-lim, lim, 2) * 1e6
        gx, gy = np.meshgrid(g, g)
        ax.plot_surface(gx, gy, np.zeros_like(gx), color="0.7", alpha=0.4)
        ax.set_xlim(-lim * 1e6, lim * 1e6)
        ax.set_ylim(-lim * 1e6, lim * 1e6)
        ax.set_zlim(0, 2 * lim * 1e6)
        ax.set_xlabel("x [µm]")
        ax.set_ylabel("y [µm]")
        ax.set_zlabel("z [µm]")
        ax.set_title(f"t = {step * self.dt * 1e3:.3g} ms")
        return sc, label

    def extent(self, frames) -> float:
        """Half-width of the view [m]: everything of the chosen frames, at least 6 r."""
        m = 0.0
        for _, cols, rows in frames:
            xyz = rows[:, [cols.index(k) for k in ("x", "y")]]
            m = max(m, np.abs(xyz).max(), rows[:, cols.index("z")].max() / 2)
        return max(m * 1.1, 6 * 10.3e-6)


def render(run, times, mode, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    snap = run if isinstance(run, Snapshots) else Snapshots(run)
    snap.check_times(times)
    frames = [snap.nearest(t) for t in times]
    fig = plt.figure(figsize=(3.6 * len(frames) + 0.8, 3.8))
    sc = label = None
    for k, fr in enumerate(frames):   # each panel zoomed on its own frame (fragments fly apart)
        ax = fig.add_subplot(1, len(frames), k + 1, projection="3d")
        ax.view_init(elev=12, azim=-60)
        sc, label = snap.draw(ax, fr, mode, snap.extent([fr]))
    fig.subplots_adjust(left=0.0, right=0.9, bottom=0.05, top=0.92, wspace=0.05)
    fig.colorbar(sc, ax=fig.axes, shrink=0.6, label=label, pad=0.02)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def animate(run, mode, out, fps=8):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    snap = run if isinstance(run, Snapshots) else Snapshots(run)
    lim = snap.extent(snap.frames)
    fig = plt.figure(figsize=(4.6, 4.4))
    ax = fig.add_subplot(projection="3d")

    def frame(k):
        ax.clear()
        ax.view_init(elev=12, azim=-60)
        snap.draw(ax, snap.frames[k], mode, lim)

    FuncAnimation(fig, frame, frames=len(snap.frames)).save(out, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return out


MODES = ("charge", "total", "fragment")


def main(argv=None):
    from . import cli

    p = cli.parser(__doc__, "snapshots.py")
    p.add_argument("run", metavar="RUN", help="a run folder of driver/run.py")
    p.add_argument("--times", type=cli.seconds, nargs="+", default=None,
                   help="times [s] of the panels (default: 0, 1e-4, 1e-3 where the run reaches them, and its end)")
    p.add_argument("--color", type=cli.one_of(*MODES), default="charge", help="|".join(MODES))
    p.add_argument("--out", default=None, help="image (default: RUN/snapshots.png): .png, .pdf, .svg ...")
    p.add_argument("--gif", default=None, help="also write every frame as an animated GIF (.gif)")
    return cli.guarded(p, argv, _main)


def _main(a):
    from . import cli

    snap = Snapshots(a.run)                 # the folder checked before any work
    times = a.times if a.times is not None else snap.default_times()
    snap.check_times(times)
    if a.color == "fragment" and snap.folder.contacts is None:
        raise runfolder.AnalysisError(snap.run / "contacts.dump", "no such file",
                                      "--color fragment needs the run's contact list; use --color charge")
    if a.color == "total":
        snap.total_density_possible()
    out = a.out or str(Path(a.run) / "snapshots.png")
    cli.check_output(out, "--out", inputs=[snap.folder], suffixes=cli.plot_suffixes())
    if a.gif:
        cli.check_output(a.gif, "--gif", inputs=[snap.folder], suffixes=(".gif",))
    print(render(snap, times, a.color, out))
    if a.gif:
        print(animate(snap, a.color, a.gif))
    return 0
