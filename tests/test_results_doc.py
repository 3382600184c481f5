"""docs/results.md and docs/tracking.md are made of sections that their scripts remake one input at a time;
docs/tracking.md's DAgger table measures its students against what the clip's phase alone predicts."""

from __future__ import annotations

import numpy as np

from docs import sections
from docs.phase_alone import phase_alone_error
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
    assert list(found) == "samcon mpc imported feedback pushed tvlqr dagger ppo-walk mlp-pushed pictures".split()
    for key, text in found.items():
        assert text.lstrip().startswith("#") and "Made by" in text, key
        assert ("games105_" in text) == (key == "imported"), key


def test_a_remade_section_keeps_the_rows_and_pictures_of_the_sweeps_it_does_not_remake():
    from docs.sections import with_kept_rows

    def section(runs: str, rows: list[str], pictures: list[str]) -> str:
        table = ["| clip | sweep file | root (m) |", "|---|---|---|", *rows]
        return "\n".join(
            ["## mpc", "", f"Made by `python docs/tracking_results.py {runs}`.", "", *table, "", *pictures]
        )

    def row(clip: str, sweep: str, error: str) -> str:
        return f"| {clip} | `experiments/{sweep}.yaml` | {error} |"

    old = section(
        "runs/a runs/b",
        [row("walk", "a", "0.1"), row("run", "b", "0.2"), row("jump", "b", "0.3"), row("cartwheel", "a", "0.4")],
        ["![a](a.png)"],
    )
    new = section("runs/b runs/c", [row("run", "b", "0.5"), row("spinkick", "c", "0.6")], ["![c](c.png)"])
    merged = with_kept_rows(old, new, {"b", "c"})
    assert "Made by `python docs/tracking_results.py runs/a runs/b runs/c`." in merged
    table = [line for line in merged.split("\n") if line.startswith("| ") and "sweep file" not in line]
    assert table == [
        row("walk", "a", "0.1"),
        row("run", "b", "0.5"),
        row("cartwheel", "a", "0.4"),
        row("spinkick", "c", "0.6"),
    ]
    assert merged.index("![c](c.png)") < merged.index("![a](a.png)")
    assert with_kept_rows("", new, {"b", "c"}) == new


def test_the_phase_alone_guesses_labels_that_follow_the_phase_and_not_those_that_follow_the_state():
    """docs/tracking.md's yardstick for a DAgger student: labels that are a function of the clip's phase
    (the observation's last two entries) are guessed from the earlier rows nearest in phase; labels that
    follow the rest of the state are not, and cost their whole variance."""
    rng = np.random.default_rng(0)
    phase, state = rng.uniform(0, 2 * np.pi, 500), rng.standard_normal((500, 3))
    obs = np.c_[state, np.sin(phase), np.cos(phase)]
    by_phase = np.c_[np.sin(phase), np.cos(2 * phase)]
    assert phase_alone_error(obs, by_phase, 300, 100) < 0.01
    assert 0.9 < phase_alone_error(obs, state[:, :2], 300, 100) < 1.3
    copies = by_phase.copy()
    copies[400:] = 100.0  # rows after those guessed (the last labelling's copies) play no part
    assert phase_alone_error(obs, copies, 300, 100) == phase_alone_error(obs, by_phase, 300, 100)
