"""pytest plugin for the ``vcan`` tests: run them where a real vcan0 is.

Test modules load it with ``pytest_plugins = ["tests.vcan.pytest_plugin"]``.

- Directly usable vcan0 (host or inside the guest): nothing changes; inside
  the guest each test's outcome is also appended as a JSON line to
  ``$STABMON_VCAN_REPORT`` for the host to read, and at the start of the
  session the guest's speed is measured and the time scale the daemon tests
  run at is set in ``$STABMON_TIME_SCALE`` (:mod:`tests.vcan.speed`).
- QEMU: after selection (``-k``/``-m`` already applied), every selected
  ``vcan`` test is replaced by a proxy item with the same node id. The first
  proxy to run boots ONE guest that runs all of them in one pytest session;
  each proxy then reports its test's guest outcome (pass, failure with the
  guest's traceback, skip with the guest's reason) and the guest's
  ``record_property`` figures. The boot time and per-test durations are shown
  in the terminal summary.
- Neither: the ``vcan`` tests are skipped with the reason from
  :func:`tests.vcan.environment.detect`.

``$STABMON_VCAN_TIMEOUT`` overrides the guest session's time limit (seconds).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.vcan import environment, guest, speed, warm

REPORT_ENV = "STABMON_VCAN_REPORT"
#: pytest-timeout per test inside the guest, s
GUEST_TEST_TIMEOUT_S = 1200
#: guest session time limit: boot allowance + per-test allowance, s
GUEST_BOOT_ALLOWANCE_S = 120
GUEST_PER_TEST_S = 600
GUEST_SESSION_MAX_S = 3600


# --- inside the guest: the time scale, one JSON line per test -------------------------

_phases: dict[str, list] = {}
_scale: speed.Choice | None = None


def pytest_configure(config) -> None:
    global _scale
    if os.environ.get(guest.GUEST_ENV) and _scale is None:
        _scale = speed.apply_in_guest()


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def pytest_runtest_logreport(report) -> None:
    name = os.environ.get(REPORT_ENV)
    if not name or not os.environ.get(guest.GUEST_ENV):
        return
    path = Path(os.environ.get("STABMON_VCAN_RUN", ".")) / name
    _phases.setdefault(report.nodeid, []).append(report)
    if report.when != "teardown":
        return
    reports = _phases.pop(report.nodeid)
    record = {"nodeid": report.nodeid, "outcome": "passed", "text": "", "phase": "call"}
    record["duration_s"] = sum(r.duration for r in reports)
    record["call_s"] = sum(r.duration for r in reports if r.when == "call")
    record["properties"] = [list(p) for p in report.user_properties]
    record["time_scale"] = _scale.describe() if _scale is not None else None
    for r in reports:
        if r.failed:
            sections = "".join(f"\n--- {title} ---\n{body}" for title, body in r.sections)
            record.update(outcome="failed", phase=r.when, text=r.longreprtext + sections)
            break
        if r.skipped:
            if hasattr(r, "wasxfail"):
                record.update(outcome="xfailed", phase=r.when, text=r.wasxfail)
            else:
                record.update(outcome="skipped", phase=r.when, text=_skip_reason(r))
            break
    with open(path, "a") as handle:
        handle.write(json.dumps(record, default=str) + "\n")


# --- on the host: proxies for one guest session -----------------------------


@dataclass
class GuestSession:
    """One guest boot running the given node ids."""

    rootdir: Path
    inifile: Path | None
    nodeids: list[str]
    result: guest.GuestResult | None = None
    records: dict[str, dict] = field(default_factory=dict)
    error: str | None = None
    timeout_s: float = 0.0
    on_output: object = None
    warm_up: warm.WarmResult | None = None

    def __post_init__(self) -> None:
        self.timeout_s = float(
            os.environ.get("STABMON_VCAN_TIMEOUT")
            or min(GUEST_SESSION_MAX_S, GUEST_BOOT_ALLOWANCE_S + GUEST_PER_TEST_S * len(self.nodeids))
        )

    def run(self) -> None:
        argv = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:hypothesispytest"]
        argv += ["-p", "tests.vcan.pytest_plugin"]
        argv += ["-v", "-rA", "--rootdir", str(self.rootdir), f"--timeout={GUEST_TEST_TIMEOUT_S}"]
        if self.inifile is not None:
            argv += ["-c", str(self.inifile)]
        # the host already selected these node ids: no marker filter (addopts has one) in the guest
        argv += ["-m", ""]
        argv += self.nodeids
        timeout = self.timeout_s
        # compile on the host what the guest would compile ~100x slower under emulation
        self.warm_up = warm.warm_cache(guest.state_dir() / "numba")
        try:
            report_name = "pytest-report.jsonl"
            result = guest.run_in_guest(
                argv,
                cwd=self.rootdir,
                timeout_s=timeout,
                keep=True,
                run_dir_files={report_name: ""},
                env={REPORT_ENV: report_name},
                on_output=self.on_output,
            )
        except Exception as exc:  # noqa: BLE001 - every proxy reports why the guest did not run
            self.error = f"the vcan guest did not start: {type(exc).__name__}: {exc}"
            return
        self.result = result
        assert result.run_dir is not None
        for line in (result.run_dir / report_name).read_text().splitlines():
            record = json.loads(line)
            self.records[record["nodeid"]] = record
        problems = []
        if result.timed_out:
            problems.append(f"guest session timed out after {timeout:.0f} s")
        if result.guest_error:
            problems.append(f"guest failed: {result.guest_error}")
        if problems:
            self.error = "; ".join(problems)
        if not any(r["outcome"] == "failed" for r in self.records.values()) and not problems:
            shutil.rmtree(result.run_dir, ignore_errors=True)

    def describe_missing(self) -> str:
        res = self.result
        lines = [self.error or "the guest's pytest did not report this test"]
        if res is not None:
            lines.append(f"guest exit code {res.returncode}, run directory {res.run_dir}")
            lines.append("--- guest output (tail) ---")
            lines.append(res.output[-6000:])
            if res.returncode is None:
                lines.append("--- guest console (tail) ---")
                lines.append(res.console[-3000:])
        return "\n".join(lines)


class GuestTestFailed(Exception):
    """A test failed inside the guest; carries the guest's report text."""


class GuestProxyItem(pytest.Item):
    """Stands for a vcan test on the host and reports its outcome from the guest session."""

    def __init__(self, *, original: pytest.Item, **kwargs) -> None:
        super().__init__(**kwargs)
        self.original_location = original.location
        self.own_markers = list(original.own_markers)
        self.keywords.update(original.keywords)

    def runtest(self) -> None:
        session = self.config.stash[_SESSION_KEY]
        if session.result is None and session.error is None:
            session.run()
        record = session.records.get(self.nodeid)
        if record is None:
            raise GuestTestFailed(session.describe_missing())
        self.user_properties.extend(tuple(p) for p in record.get("properties", []))
        self.user_properties.append(("guest_duration_s", round(record["duration_s"], 2)))
        outcome = record["outcome"]
        if outcome == "skipped":
            pytest.skip(f"in the vcan guest: {record['text']}")
        if outcome == "xfailed":
            pytest.xfail(f"in the vcan guest: {record['text']}")
        if outcome == "failed":
            raise GuestTestFailed(f"failed in the vcan guest ({record['phase']}):\n{record['text']}")

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, GuestTestFailed):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        path, lineno, name = self.original_location
        return self.path, lineno, name


_SESSION_KEY = pytest.StashKey[GuestSession]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A skip reported from the guest points at the test, not at this plugin."""
    report = yield
    if isinstance(item, GuestProxyItem) and report.skipped and isinstance(report.longrepr, tuple):
        path, lineno, _ = item.original_location
        report.longrepr = (path, lineno + 1, report.longrepr[2])
    return report


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items) -> None:
    vcan_items = [item for item in items if item.get_closest_marker("vcan") is not None]
    if not vcan_items:
        return
    availability = environment.detect()
    if availability.direct:
        return
    if availability.mode is environment.Mode.UNAVAILABLE:
        for item in vcan_items:
            item.add_marker(pytest.mark.skip(reason=availability.reason))
        return
    session_run = GuestSession(
        rootdir=Path(config.rootpath),
        inifile=Path(config.inipath) if config.inipath else None,
        nodeids=[item.nodeid for item in vcan_items],
    )
    if config.getoption("capture", "fd") == "no":  # -s: show the guest's pytest output live
        session_run.on_output = lambda text: (sys.stdout.write(text), sys.stdout.flush())
    config.stash[_SESSION_KEY] = session_run
    for index, item in enumerate(items):
        if item.get_closest_marker("vcan") is not None:
            proxy = GuestProxyItem.from_parent(item.parent, name=item.name, original=item)
            if config.pluginmanager.hasplugin("timeout"):
                # the first proxy waits for the whole guest session
                proxy.add_marker(pytest.mark.timeout(session_run.timeout_s + 120))
            items[index] = proxy


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    session = config.stash.get(_SESSION_KEY, None)
    if session is None or (session.result is None and session.error is None):
        return
    tr = terminalreporter
    tr.section("vcan QEMU guest session")
    res = session.result
    if res is not None:
        boot = f"{res.boot_s:.1f} s" if res.boot_s is not None else "not reached"
        stages = ", ".join(f"{k} {v:.2f}" for k, v in res.stage_times.items())
        tr.write_line(f"one guest boot for {len(session.nodeids)} tests: boot (QEMU start to vcan0 up) {boot}, "
                      f"whole run {res.wall_s:.1f} s, guest pytest exit code {res.returncode}"
                      + (f" ({res.boot_attempts} boots: QEMU failed during boot)" if res.boot_attempts > 1 else ""))
        tr.write_line(f"guest uptime at /init stages, s: {stages}")
    scales = {r.get("time_scale") for r in session.records.values()} - {None}
    for line in sorted(scales):
        tr.write_line(f"guest {line}")
    if session.warm_up is not None:
        w = session.warm_up
        tr.write_line(f"host numba warm-up for the guest: {w.seconds:.1f} s, cache files {w.files_before} -> {w.files_after}"
                      + ("" if w.ok else f"; a warm-up command failed:\n{w.output}"))
    for nodeid in session.nodeids:
        record = session.records.get(nodeid)
        if record is None:
            tr.write_line(f"  {nodeid}: no report")
            continue
        props = ", ".join(f"{k}={v}" for k, v in record.get("properties", []))
        tr.write_line(f"  {record['duration_s']:7.2f} s  {record['outcome']:8s} {nodeid}" + (f"  [{props}]" if props else ""))
    if session.error:
        tr.write_line(f"guest session problem: {session.error}")
