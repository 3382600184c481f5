"""docs/results.md and docs/tracking.md are made of sections that their scripts remake one input at a time."""

from __future__ import annotations

from docs import sections
from tests.conftest import ROOT


def test_a_run_replaces_the_sections_it_makes_and_keeps_the_others_in_their_order():
    old = sections.merged("# old header\n", "", {"a": "A\n", "b": "B\n", "c": "C\n"})
    new = sections.merged("# header\n", old, {"b": "B2\n", "d": "D\n"})
    assert new.startswith("# header\n") and "old header" not in new
    assert sections.read(new) == {"a": "A\n", "b": "B2\n", "c": "C\n", "d": "D\n"}
    assert list(sections.read(new)) == ["a", "b", "c", "d"]


def test_every_section_of_results_md_says_what_made_it():
    found = sections.read((ROOT / "docs" / "results.md").read_text())
    assert {"learning-Swimmer-v5", "learning-Hopper-v5", "ars-reference-Hopper-v5", "search"} <= set(found)
    assert "ppo-reference-Hopper-v5" in found
    for key, text in found.items():
        assert text.lstrip().startswith("#") and "Made by" in text, key


def test_every_section_of_tracking_md_says_what_made_it_and_imported_clips_have_their_own():
    found = sections.read((ROOT / "docs" / "tracking.md").read_text())
    assert list(found) == ["samcon", "mpc", "imported", "feedback", "dagger", "ppo-walk", "pictures"]
    for key, text in found.items():
        assert text.lstrip().startswith("#") and "Made by" in text, key
        assert ("games105_" in text) == (key == "imported"), key
