"""What a new user reads first: the ``--help`` texts (every exit status, both autopilots, the
mock's defaults) and the documents (every link inside README.md and docs/*.md resolves)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from gcs_bezier import cli
from gcs_bezier.service import FlightResult, Outcome
from sitl_mock import cli as mock_cli

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)


def _help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert cli.main(argv) == 0
    return capsys.readouterr().out


# ------------------------------------------------------------------------------- exit codes


#: how each flight ends and the exit status documented for it (README, --help): unchanged
DOCUMENTED_FLY_STATUSES = {
    Outcome.OK: 0,
    Outcome.NO_PLAN: 1,
    Outcome.UNUSABLE_MISSION: 2,
    Outcome.NOT_READY: 3,
    Outcome.ABORTED: 4,
    Outcome.NOT_ARRIVED: 5,
    Outcome.SAFETY: 6,
    Outcome.INTERRUPTED: 130,
}


def test_one_table_maps_every_flight_outcome_to_its_documented_exit_code() -> None:
    table = dict(cli.EXIT_CODES)
    assert len(table) == len(cli.EXIT_CODES)  # one line per status
    assert set(cli.FLY_EXIT_CODES) <= set(table)
    assert sorted(cli.OUTCOME_STATUSES) == sorted(o.name for o in Outcome)  # each one, once
    assert {o: cli.flight_status(o) for o in Outcome} == DOCUMENTED_FLY_STATUSES
    assert cli.FLY_EXIT_CODES == (0, 1, 2, 3, 4, 5, 6, 130)


def test_the_service_and_the_web_view_name_no_exit_status() -> None:
    """Exit statuses belong to the command line: the service and the live view say how a
    flight ends (:class:`Outcome`), never with an ``EXIT_`` name."""
    sources = sorted((ROOT / "gcs_bezier" / "service").rglob("*.py"))
    sources += sorted((ROOT / "gcs_bezier" / "web").rglob("*.py"))
    assert len(sources) > 10
    named = [p.name for p in sources if re.search(r"\bEXIT_[A-Z]", p.read_text("utf-8"))]
    assert not named, named


def test_the_result_line_says_the_outcome_and_fly_adds_its_exit_status() -> None:
    ok = FlightResult(Outcome.OK, drones={})
    assert ok.ok and ok.lines() == ["result: OK"]
    held = FlightResult(Outcome.ABORTED, reason="d2: link lost")
    assert not held.ok
    assert held.lines() == ["result: FAILED: aborted", "reason: d2: link lost"]
    assert cli.flight_lines(held, 4, 2.0) == ["result: FAILED: aborted (exit 4)", *held.lines()[1:]]
    assert [o for o in Outcome if FlightResult(o).ok] == [Outcome.OK]


def test_top_level_help_lists_every_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(["--help"], capsys)
    for code, meaning in cli.EXIT_CODES:
        assert re.search(rf"^\s+{code}\s+{re.escape(meaning)}$", text, re.M), code


def test_fly_help_lists_its_exit_codes_and_both_autopilots(
    capsys: pytest.CaptureFixture[str],
) -> None:
    text = _help(["fly", "--help"], capsys)
    codes = [int(c) for c in re.findall(r"^\s+(\d+)\s+\S", text.split("exit status:")[1], re.M)]
    assert codes == list(cli.FLY_EXIT_CODES)
    assert "PX4" in text and "ArduPilot" in text
    assert "rtl" in text and "--plan-out" in text
    top = _help(["--help"], capsys)
    line = next(ln for ln in top.splitlines() if ln.strip().startswith("fly"))
    assert "ArduPilot" in line and "(PX4)" not in line


def test_sitl_mock_help_shows_the_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    parser = mock_cli.build_parser()
    text = " ".join(parser.format_help().split())
    for option, default in (
        ("--vehicles", "1"),
        ("--flavor", "px4"),
        ("--spawn", "grid:3"),
        ("--speed-factor", "1.0"),
        ("--host", "127.0.0.1"),
        ("--physics-rate", "250.0"),
        ("--seed", "0"),
        ("--clock-rate", "1.0"),
    ):
        assert parser.get_default(option.lstrip("-").replace("-", "_")) is not None
        after = text.split(f"{option} ", 2)[-1]
        assert f"(default: {default})" in after.split(" --")[0], option
    assert "(default: None)" not in text and "(default: False)" not in text


# ------------------------------------------------------------------------------- documents


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = _FENCE.sub("", path.read_text(encoding="utf-8"))
    return {_anchor(m) for m in re.findall(r"^#{1,6}\s+(.+?)\s*#*$", text, re.M)}


def _links(path: Path) -> list[str]:
    return _LINK.findall(_FENCE.sub("", path.read_text(encoding="utf-8")))


def test_anchor_slugs_as_github_makes_them() -> None:
    assert _anchor("Message signing (MAVLink 2)") == "message-signing-mavlink-2"
    assert (
        _anchor("Peer locking and duplicate system ids") == "peer-locking-and-duplicate-system-ids"
    )
    assert _anchor("`on_abort`: rtl") == "on_abort-rtl"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_inside_the_documents_resolves(doc: Path) -> None:
    broken = []
    for link in _links(doc):
        if re.match(r"^[a-z]+:", link):  # https:, mailto: ...: not ours to check
            continue
        target, _, anchor = link.partition("#")
        path = (doc.parent / target).resolve() if target else doc
        if not path.exists():
            broken.append(f"{link}: no file {target}")
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
            broken.append(f"{link}: no section #{anchor} in {path.name}")
    assert not broken, broken
    assert _links(ROOT / "docs" / "operations.md")  # the check reads links at all


def test_the_readme_says_how_to_reach_the_commands() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert ". .venv/bin/activate" in text  # or .venv/bin/gcs-bezier
    assert "not built yet" not in text and "is unused" not in text
    codes = " ".join(text.split("Exit status: 0 arrived")[1].split("\n-")[0].split())
    for code in cli.FLY_EXIT_CODES:
        assert f" {code} " in f" 0 {codes}", code
