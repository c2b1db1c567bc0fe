"""The project's one base exception and the CLI's one mapping from exceptions to exit statuses:
every exception class of gcs_bezier derives from GcsBezierError (keeping its other bases), and
one that a command lets through ends as one line and its mapped status, never a traceback."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import gcs_bezier
from gcs_bezier import cli
from gcs_bezier.errors import GcsBezierError, UsageError
from gcs_bezier.frames import FrameError
from gcs_bezier.limits import FileTooLarge
from gcs_bezier.link import LinkError, LinkTimeout
from gcs_bezier.mission import MissionError
from gcs_bezier.plan import PlanFormatError
from gcs_bezier.report import ReportError
from gcs_bezier.service import FlightError
from gcs_bezier.service.fence import GeofenceUnusable
from gcs_bezier.service.worker import WorkerDied
from gcs_bezier.skyc import SkycExportError


def _project_exceptions() -> list[type[BaseException]]:
    """Every public exception class defined in a gcs_bezier module."""
    found = []
    for info in pkgutil.walk_packages(gcs_bezier.__path__, "gcs_bezier."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if (
                inspect.isclass(obj)
                and issubclass(obj, BaseException)
                and obj.__module__ == module.__name__
                and not name.startswith("_")
            ):
                found.append(obj)
    return found


def test_every_project_exception_derives_from_the_base() -> None:
    kinds = _project_exceptions()
    assert {MissionError, LinkError, FlightError, WorkerDied, UsageError} <= set(kinds)
    assert [k for k in kinds if not issubclass(k, GcsBezierError)] == []


@pytest.mark.parametrize(
    ("kind", "other"),
    [
        (MissionError, ValueError),
        (PlanFormatError, ValueError),
        (FrameError, ValueError),
        (FileTooLarge, ValueError),
        (GeofenceUnusable, ValueError),
        (WorkerDied, RuntimeError),
        (LinkTimeout, TimeoutError),
    ],
)
def test_other_bases_are_kept(kind: type[Exception], other: type[Exception]) -> None:
    assert issubclass(kind, other) and issubclass(kind, GcsBezierError)


@pytest.mark.parametrize(
    ("exc", "status"),
    [
        (UsageError("bad option"), cli.EXIT_USAGE),
        (MissionError(["drones: required"], "m.yaml"), cli.EXIT_USAGE),
        (PlanFormatError("p.json: not JSON"), cli.EXIT_USAGE),
        (ReportError("DIR: no flight.jsonl"), cli.EXIT_USAGE),
        (LinkError("udp://x: bad URL"), cli.EXIT_USAGE),
        (LinkTimeout("no HEARTBEAT"), cli.EXIT_USAGE),
        (FrameError("origin unknown"), cli.EXIT_USAGE),
        (SkycExportError("too far from the plan"), cli.EXIT_NO_PLAN),
        (WorkerDied("the planning process died"), cli.EXIT_NO_PLAN),
        (GcsBezierError("anything else"), cli.EXIT_NO_PLAN),
    ],
)
def test_exit_status_table(exc: GcsBezierError, status: int) -> None:
    assert cli.exit_status(exc) == status


def test_the_table_names_project_exceptions() -> None:
    for qualified, _ in cli.ERROR_STATUSES:
        module, _, name = qualified.rpartition(".")
        assert issubclass(getattr(importlib.import_module(module), name), GcsBezierError)


def test_an_error_a_command_lets_through_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def fails(args: object) -> int:
        raise FrameError("d1: origin 12 km from the mission origin")

    monkeypatch.setattr(cli, "cmd_report", fails)
    assert cli.main(["report", "somewhere"]) == cli.EXIT_USAGE
    out, err = capsys.readouterr()
    assert out == "" and err == "d1: origin 12 km from the mission origin\n"
