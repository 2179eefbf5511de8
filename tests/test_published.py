"""No published result is hand-written: each result section the docs publish (issue 22's
list) is a study's generated block, under its section's heading, whose header names the study
that made it (analysis.blocks; runner.study)."""

import re

import pytest

from torobo_sim import paths
from torobo_sim.analysis import blocks

# (document, the heading the block stands under, block, the study that writes it)
PUBLISHED = (
    ("analysis/REPRODUCTION.md", None, "reproduction", "full"),
    ("README.md", "## What came out", "what-came-out", "full"),
    ("docs/experiments.md", "## Full experiments and the reproduction", "full-summary", "full"),
    ("docs/experiments.md", "## Beyond the study", "sensor-faults", "sensor_faults"),
    ("docs/experiments.md", "## Beyond the study", "graded-policy", "graded"),
    ("docs/learned_policy.md", "## What came out (Task 1)", "learned-fronts", "learned_fronts"),
    ("docs/sweeps.md", "## The sensitivity study", "task1-sensitivity", "task1_sensitivity"),
    *(("docs/fast_path.md", None, f"agreement-{t}_float32", "float32") for t in ("task1", "task2", "task3")),
)


# Studies not yet run on the current code: their sections must be empty places (the two marker
# lines), never hand-written figures. Remove a study from here once `torobo-sim study NAME` ran.
NOT_RUN_YET: set = set()


def _heading_above(text: str, pos: int) -> str | None:
    heads = [m.group(0) for m in re.finditer(r"^## .*$", text[:pos], re.M)]
    return heads[-1] if heads else None


@pytest.mark.parametrize("doc,heading,block,study", PUBLISHED, ids=[f"{d}#{b}" for d, _h, b, _s in PUBLISHED])
def test_each_published_section_is_its_studys_generated_block(doc, heading, block, study):
    text = (paths.ROOT / doc).read_text(encoding="utf-8")
    found = [m for m in blocks.BLOCK.finditer(text) if m.group("name") == block]
    assert len(found) == 1, f"{doc}: expected one block {block!r}"
    if study in NOT_RUN_YET:
        assert found[0].group("body") == "", f"{doc}#{block}: hand-written text where study {study} writes"
        return
    info = blocks.parse_header(found[0].group("body"))
    assert info is not None, f"{doc}#{block} is not a study's block yet: run torobo-sim study {study}"
    assert info["study"] == study and info["logs"], f"{doc}#{block}: made by {info['study']!r}, from no logs?"
    if heading is not None:
        assert _heading_above(text, found[0].start()) == heading
    if block == "reproduction":
        assert text.startswith("<!-- generated: reproduction -->"), "REPRODUCTION.md is the full study's block"
