"""The accuracy report regenerates (--quick) with every number from the run, and its checks hold."""


import accuracy_report  # noqa: E402
import extreme_cases  # noqa: E402


def test_quick_report_regenerates(tmp_path):
    text = accuracy_report.build(tmp_path, quick=True)
    assert (tmp_path / "accuracy_report.md").read_text() == text
    assert (tmp_path / "pareto_resolution.png").stat().st_size > 1000
    assert "**392** (default)" in text and "**warm** (default)" in text
    assert "| **NO** |" not in text            # every extreme case ended checked or in a named error
    assert "nan" not in text.lower()


def test_extreme_cases_name_their_limits():
    rows = extreme_cases.bem_cases(quick=True)
    assert all(r["ok"] for r in rows), rows
    assert any("overlap" in r["outcome"] for r in rows)
    assert any("kappa_p must be > 0" in r["outcome"] for r in rows)
