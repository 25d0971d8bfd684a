"""Any deck LAMMPS accepts runs the same through the driver (issue 15, item 1): a run inside an
included file, an if branch, a label/jump loop, several runs, run N every M — with the
electrostatic callback attached, the stop rule, checkpoints and the step count right.

Each variant is a copy of inputs/impact.lmp whose last line (the one run) is replaced; the
reference is the unchanged deck.  Charged, kappa_p = 1 (exact Coulomb forces through the
callback every 40 steps), 2 microseconds of free flight before the impact: nothing chaotic
happens, so every variant must end where the reference ends."""
import json

import numpy as np
import pytest

from conftest import INPUTS
from lammps_plugin.deck import DeckSyntaxError, read_commands, split_words
from lammps_plugin.runner import DeckError, run_deck

VARS = {"charged": 1, "kappa_p": 1, "tmax": 2e-6, "dump_every": 100, "thermo_every": 100}
RUN_LINE = "run $(round(v_tmax/v_dtC)) upto"


def variant(tmp_path, name, last: str, extra_files: dict | None = None):
    text = (INPUTS / "impact.lmp").read_text()
    assert text.rstrip().endswith(RUN_LINE)
    d = tmp_path / name
    d.mkdir()
    (d / "deck.lmp").write_text(text.rstrip()[: -len(RUN_LINE)] + last + "\n")
    for fname, body in (extra_files or {}).items():
        (d / fname).write_text(body)
    return d / "deck.lmp"


def final_positions(run_dir):
    text = (run_dir / "atoms.dump").read_text().split("ITEM: TIMESTEP")[-1]
    rows = np.array([[float(v) for v in r.split()] for r in text.split("ITEM: ATOMS")[1].strip().splitlines()[1:]])
    return rows[np.argsort(rows[:, 0]), 2:5]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    res = run_deck(INPUTS / "impact.lmp", VARS, out, progress=False)
    return res.summary, final_positions(out)


@pytest.mark.parametrize("name, last, files", [
    ("include", "include dorun.lmp", {"dorun.lmp": RUN_LINE + "\n"}),
    ("if", 'if "${charged} == 1" then "run $(round(v_tmax/v_dtC))" else "print never"', {}),
    ("loop", "variable half equal round(v_tmax/v_dtC/2)\nvariable i loop 2\nlabel again\nrun ${half}\n"
             "next i\njump SELF again\nprint after-the-loop", {}),
    ("jump_file", "jump second.lmp go", {"second.lmp": "print skipped\nlabel go\nrun 400\nrun 400\n"}),
    ("every", "run 800 every 200 \"print 'EVERY $(step)'\"", {}),
])
def test_deck_structures_run_like_the_plain_deck(tmp_path, reference, name, last, files):
    ref_summary, ref_x = reference
    deck = variant(tmp_path, name, last, files)
    out = tmp_path / f"{name}_run"
    res = run_deck(deck, VARS, out, progress=False)
    s = res.summary
    assert s["steps"] == ref_summary["steps"] == 800
    assert s["bem_mode"] == "coulomb" and s["n_bem_updates"] >= ref_summary["n_bem_updates"]
    log = (out / "log.lammps").read_text()
    assert np.abs(final_positions(out) - ref_x).max() < 1e-12   # positions of ~1e-4 m
    if name == "every":
        assert [int(line.split()[1]) for line in log.splitlines() if line.startswith("EVERY ")] == [200, 400, 600, 800]
    if name == "loop":
        assert "after-the-loop" in log and log.count("next i") == 2   # two passes, then out of the loop
    if name == "jump_file":
        assert "skipped" not in [line.strip() for line in log.splitlines()]
    assert json.loads((out / "summary.json").read_text())["steps"] == 800


def test_a_loop_run_reaches_the_stop_rule_and_checkpoints(tmp_path):
    """A neutral deck whose run sits in a loop: checkpoints are written inside the loop, and the
    stop rule (nothing changes over settle_window) is not taken in by the steady free flight
    before the wall (10 um at 0.25 m/s: 40 us, longer than both runs): both run to the end."""
    deck = variant(tmp_path, "loopck", "variable i loop 2\nlabel a\nrun 4000\nnext i\njump SELF a")
    out = tmp_path / "ck"
    res = run_deck(deck, {"charged": 0, "tmax": 1e-5, "settle_window": 2e-6}, out, progress=False,
                   checkpoint_every=1)
    ck = json.loads((out / "checkpoint.json").read_text())
    assert ck["step"] > 0 and (out / ck["restart"]).exists() and len(list(out.glob("checkpoint.*.restart"))) == 1
    assert res.summary["steps"] == 8000        # the stop rule waits for the wall (before: it stopped both)


def test_bad_jump_is_one_clear_error(tmp_path):
    deck = variant(tmp_path, "badjump", "jump SELF nowhere")
    with pytest.raises(DeckError, match=r"deck deck.lmp: jump: label nowhere was not found in .*deck.lmp"):
        run_deck(deck, VARS, tmp_path / "bj", progress=False)
    deck = variant(tmp_path, "badinc", "include missing.lmp")
    with pytest.raises(DeckError, match="cannot open input file missing.lmp"):
        run_deck(deck, VARS, tmp_path / "bi", progress=False)


def test_reading_follows_lammps_rules():
    text = 'print "a # not a comment" # a comment\nfix 1 all &\n  nve\n\nprint """two\nlines"""\n# only comment\n'
    assert read_commands(text) == ['print "a # not a comment"', "fix 1 all    nve", 'print """two\nlines"""']
    assert split_words('if "${a} > 1" then "print \'x y\'" else \'print z\'') == \
        ["if", "${a} > 1", "then", "print 'x y'", "else", "print z"]
    with pytest.raises(DeckSyntaxError, match="unbalanced quote"):
        split_words('print "open')
