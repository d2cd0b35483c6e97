"""Golden outputs (tests/golden/*.json) still come out of today's code, and the docs come out of them.

A failure here is a changed behaviour: look at the difference, and if it is intended run
`hilnav docs --refresh --only NAME` and `hilnav docs`, and commit the new golden file with the change.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilnav.docgen import SHARED_DATA, Golden, differences, render, run_golden, stale_docs
from hilnav.doctables import GOLDENS, TABLES

ROOT = Path(__file__).resolve().parents[2]
DATA = (ROOT / SHARED_DATA).resolve()


def test_every_golden_is_committed():
    missing = [g.name for g in GOLDENS if not g.path(ROOT).exists()]
    assert not missing, f"golden files not committed: {missing}; run `hilnav docs --refresh`"


def test_docs_match_golden_outputs():
    assert stale_docs(ROOT, TABLES) == [], "run `hilnav docs` and commit the docs"


@pytest.mark.parametrize("golden", [g for g in GOLDENS if g.ci], ids=lambda g: g.name)
def test_golden_reproduces(golden: Golden):
    if not golden.available(DATA):
        pytest.skip(f"{DATA} lacks {golden.needs}")
    expected = json.loads(golden.path(ROOT).read_text())
    actual = run_golden(golden, DATA)
    diffs = list(differences(expected, actual, golden.rtol, golden.atol, golden.ignore))
    assert not diffs, f"{golden.name} changed ({len(diffs)} places):\n" + "\n".join(diffs[:30])


def test_differences_finds_each_kind():
    ign = frozenset({"t"})
    assert list(differences({"a": 1.0, "t": 5}, {"a": 1.0 + 1e-12, "t": 6}, 1e-9, 0.0, ign)) == []
    found = list(differences({"a": [1.0, 2.0], "b": "x", "c": 1}, {"a": [1.0], "b": "y", "d": 1}, 0.0, 0.0, ign))
    assert any("$.a: 2 items golden, 1 now" in f for f in found)
    assert any("$.b: golden 'x', now 'y'" in f for f in found)
    assert any("$.c: missing now" in f for f in found) and any("$.d: new key" in f for f in found)
    assert list(differences({"a": 1.0}, {"a": 1.1}, 0.01, 0.0, ign)) == ["$.a: golden 1.0, now 1.1"]
    assert list(differences(float("nan"), float("nan"), 0.0, 0.0, ign)) == []


def test_render_rewrites_blocks_and_names_unknown_ones():
    text = "a\n<!-- generated: t1 -->\nold\n<!-- end generated -->\nb\n"
    out = render(text, {"t1": lambda g: f"value {g['x']}"}, {"x": 3}, "doc.md")
    assert out == "a\n<!-- generated: t1 -->\nvalue 3\n<!-- end generated -->\nb\n"
    with pytest.raises(KeyError, match=r"doc\.md: generated block 't1' has no generator"):
        render(text, {}, {}, "doc.md")
    with pytest.raises(KeyError, match="needs golden output 'x'"):
        render(text, {"t1": lambda g: g["x"]}, {}, "doc.md")
