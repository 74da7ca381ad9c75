"""The committed block diagrams (diagrams/, teleop_drake.apps.diagram_export) match what the code builds."""

from __future__ import annotations

from teleop_drake.apps.diagram_export import (
    ANALYSIS_BLOCKS,
    BLOCKS,
    DIAGRAM_DIR,
    build_graphviz,
    normalized_graphviz,
)


def test_committed_diagrams_match_the_code():
    """Every diagram the code builds is committed as .dot with the same (normalized) text, and as .svg;
    run `teleop-drake diagram` after changing a block's ports or wiring."""
    built = build_graphviz()
    assert set(built) == {
        "teleop_diagram",
        "analysis_diagram",
        *(f"block_{b}" for b in BLOCKS + ANALYSIS_BLOCKS),
    }
    for stem, text in built.items():
        committed = DIAGRAM_DIR / f"{stem}.dot"
        assert committed.is_file(), f"{committed} missing: run teleop-drake diagram"
        assert committed.read_text() == text, f"{committed} is stale: run teleop-drake diagram"
        assert (DIAGRAM_DIR / f"{stem}.svg").stat().st_size > 1000


def test_normalization_is_id_independent():
    """Two texts that differ only in Drake's system ids normalize to the same text."""
    a = "digraph _12 {\nsubgraph cluster12diagram {\ns7 [label=x];\ns7:y0 -> s9:u0;\n}}"
    b = "digraph _40 {\nsubgraph cluster40diagram {\ns3 [label=x];\ns3:y0 -> s5:u0;\n}}"
    assert normalized_graphviz(a) == normalized_graphviz(b)
    assert normalized_graphviz(a) != normalized_graphviz(a.replace("s9", "s7"))
