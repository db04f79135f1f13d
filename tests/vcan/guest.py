"""Run a command inside a QEMU guest that has a real ``vcan0``.

The guest is the Debian kernel of :mod:`tests.vcan.image` under QEMU software
emulation (TCG; KVM is never used), with no network interface
(``-nic none``). The host's root is its read-only root over 9p, so the host's
Python, virtual environment and can-utils run unchanged inside; the run
directory is a second, writable 9p share mounted at the same path, so paths
inside the guest equal paths on the host.

Command line (from the repository root)::

    python -m tests.vcan.guest prepare [--refresh]
    python -m tests.vcan.guest run [--timeout S] [--smp N] [--memory MB] [--keep] -- CMD [ARG...]

``run`` prints the command's output and exits with its exit code (124 on timeout,
125 when the guest failed before running it).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import shutil
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tests.vcan import image as guest_image
from tests.vcan import warm

QEMU = "qemu-system-x86_64"
#: the emulated CPU model (``-cpu``); $STABMON_VCAN_CPU overrides it
DEFAULT_CPU = "max"
CPU_ENV = "STABMON_VCAN_CPU"
#: environment variable set inside the guest (tests run directly there)
GUEST_ENV = "STABMON_VCAN_GUEST"
#: host variables handed to the guest command as they are
#: (``STABMON_TIME_SCALE`` given on the host is the guest's k instead of the measured one: tests.vcan.speed)
PASSED_ENV = ("PATH", "LANG", "LC_ALL", "TZ", "PYTHONPATH", "CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE",
              "STABMON_VCAN_REAL_TIME", "STABMON_TIME_SCALE")


class GuestError(RuntimeError):
    """The guest could not be started."""


@dataclass(frozen=True)
class GuestResult:
    """What one guest boot gave back."""

    returncode: int | None  #: exit code of the command, None if it never finished
    output: str  #: its stdout and stderr, interleaved
    console: str  #: the guest's serial console (kernel and /init messages)
    boot_s: float | None  #: wall time from starting QEMU to vcan0 being up, s
    wall_s: float  #: wall time from starting QEMU to its exit, s
    timed_out: bool
    guest_error: str | None  #: /init's message when it failed before the command
    stage_times: dict[str, float] = field(default_factory=dict)  #: guest uptime at each /init stage, s
    run_dir: Path | None = None  #: kept run directory (``keep=True``), else None
    boot_attempts: int = 1  #: boots it took (a QEMU that crashed during boot is retried)

    @property
    def ok(self) -> bool:
        return self.returncode == 0


def qemu_available() -> str | None:
    """None when QEMU can be used, else why not."""
    if shutil.which(QEMU) is None:
        return f"{QEMU} not installed (apt-get install qemu-system-x86)"
    return None


def _command_script(argv: Sequence[str], cwd: Path, env: Mapping[str, str]) -> str:
    lines = ["set -e", f"cd {shlex.quote(str(cwd))}"]
    lines += [f"export {key}={shlex.quote(value)}" for key, value in env.items()]
    lines.append("set +e")
    lines.append("exec " + " ".join(shlex.quote(arg) for arg in argv))
    return "\n".join(lines) + "\n"


def guest_environment(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """The command's environment: a few host variables, the guest marker, tmpfs HOME and TMPDIR."""
    env = {key: os.environ[key] for key in PASSED_ENV if key in os.environ}
    venv_bin = str(Path(sys.executable).parent)
    path = env.get("PATH", "/usr/local/bin:/usr/bin:/bin:/usr/local/sbin:/usr/sbin:/sbin")
    if venv_bin not in path.split(":"):
        path = venv_bin + ":" + path
    for sbin in ("/usr/sbin", "/sbin"):
        if sbin not in path.split(":"):
            path += ":" + sbin
    env.update(
        PATH=path,
        HOME="/tmp/home",
        TMPDIR="/tmp",
        PYTHONDONTWRITEBYTECODE="1",
        PYTHONUNBUFFERED="1",
        **{GUEST_ENV: "1"},
    )
    env.setdefault("LANG", "C.UTF-8")
    if extra:
        env.update(extra)
    return env


def state_dir() -> Path:
    """Writable directory kept across boots: the guest's numba cache (``numba/``, compiled for
    the generic CPU; :mod:`tests.vcan.warm` fills it on the host)."""
    return guest_image.cache_dir() / "guest-state"


#: guest directories that are fresh tmpfs mounts, hiding what the host has there
_GUEST_TMPFS = (Path("/tmp"), Path("/run"))


def hidden_by_guest_tmpfs(path: Path) -> bool:
    """True when ``path`` lies under a directory the guest mounts a tmpfs over
    (a checkout under /tmp would otherwise be invisible in the guest)."""
    path = Path(os.path.realpath(path))
    return any(path == top or top in path.parents for top in _GUEST_TMPFS)


def qemu_argv(
    img: guest_image.GuestImage,
    run_dir: Path,
    smp: int,
    memory_mb: int,
    state: Path | None = None,
    work: Path | None = None,
    cpu: str = "max",
) -> list[str]:
    """QEMU's command line: TCG only, no NIC, host root read-only, the writable run share,
    (``state``) a writable share kept across boots and (``work``) the working directory
    read-only, each mounted at its host path."""
    for path in (run_dir, state, work):
        if path is not None and (any(ch.isspace() for ch in str(path)) or "," in str(path)):
            raise GuestError(f"shared directory {path} must not contain spaces or commas")
    cmdline = f"console=ttyS0 panic=-1 quiet loglevel=4 mitigations=off stabmon.run={run_dir}"
    if state is not None:
        cmdline += f" stabmon.state={state}"
    if work is not None:
        cmdline += f" stabmon.work={work}"
    return [
        QEMU,
        "-accel", "tcg",
        "-machine", "pc",
        "-cpu", cpu,
        "-smp", str(smp),
        "-m", str(memory_mb),
        "-nodefaults",
        "-display", "none",
        "-monitor", "none",
        "-no-reboot",
        "-nic", "none",
        "-serial", f"file:{run_dir / 'console.log'}",
        "-kernel", str(img.kernel),
        "-initrd", str(img.initramfs),
        "-append", cmdline,
        "-virtfs", "local,path=/,mount_tag=host,security_model=passthrough,multidevs=remap,readonly=on",
        "-virtfs", f"local,path={run_dir},mount_tag=results,security_model=none",
    ] + (["-virtfs", f"local,path={state},mount_tag=state,security_model=none"] if state else []) + (
        ["-virtfs", f"local,path={work},mount_tag=work,security_model=passthrough,multidevs=remap,readonly=on"]
        if work else []
    )  # fmt: skip


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except FileNotFoundError:
        return ""


def run_in_guest(argv: Sequence[str], *, boot_attempts: int = 2, **kwargs) -> GuestResult:
    """Boot a guest, run ``argv`` in it and power off (:func:`run_once`'s arguments).

    A guest whose QEMU died before vcan0 was up (QEMU 7.2's TCG was seen to
    crash with SIGSEGV during boot, about once in ten boots here) is booted
    again, up to ``boot_attempts`` boots in all; the command has not run then.
    The result's ``boot_attempts`` says how many boots it took."""
    for attempt in range(1, boot_attempts + 1):
        result = run_once(argv, **kwargs)
        crashed_in_boot = result.boot_s is None and result.returncode is None and not result.timed_out
        if not crashed_in_boot or attempt == boot_attempts:
            return dataclasses.replace(result, boot_attempts=attempt)
        print(f"vcan guest: QEMU failed before vcan0 was up ({result.guest_error}); booting again", file=sys.stderr)
    raise AssertionError("unreachable")


def run_once(
    argv: Sequence[str],
    *,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    timeout_s: float = 600.0,
    smp: int = 2,
    memory_mb: int = 2048,
    keep: bool = False,
    on_output: Callable[[str], None] | None = None,
    run_dir_files: Mapping[str, str] | None = None,
    img: guest_image.GuestImage | None = None,
    cpu: str | None = None,
) -> GuestResult:
    """Boot a guest, run ``argv`` in ``cwd`` (default: the current directory) and power off.

    ``on_output`` receives the command's output as it grows (polled). ``run_dir_files``
    are written into the run directory before boot; the guest sees them at the path
    ``GuestResult.run_dir``/name would have (its path is also in ``$STABMON_VCAN_RUN``).
    ``timeout_s`` bounds the whole boot; on expiry QEMU (this call's own process) is killed.
    """
    reason = qemu_available()
    if reason:
        raise GuestError(reason)
    img = img or guest_image.prepare()
    runs = guest_image.cache_dir() / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    for old in runs.iterdir():  # kept runs (failures, --keep) live three days
        if time.time() - old.stat().st_mtime > 3 * 86400:
            shutil.rmtree(old, ignore_errors=True)
    run_dir = runs / f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"
    run_dir.mkdir()
    try:
        state = state_dir()
        (state / "numba").mkdir(parents=True, exist_ok=True)
        command_env = guest_environment(env)
        command_env["STABMON_VCAN_RUN"] = str(run_dir)
        for key, value in warm.numba_env(state / "numba").items():
            command_env.setdefault(key, value)
        for name, text in (run_dir_files or {}).items():
            (run_dir / name).write_text(text)
        workdir = Path(os.path.realpath(cwd or os.getcwd()))
        (run_dir / "command.sh").write_text(_command_script(argv, workdir, command_env))
        work = workdir if hidden_by_guest_tmpfs(workdir) else None
        args = qemu_argv(img, run_dir, smp, memory_mb, state, work, cpu or os.environ.get(CPU_ENV) or DEFAULT_CPU)
        started = time.monotonic()
        boot_s = None
        timed_out = False
        seen = 0
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            while proc.poll() is None:
                if boot_s is None and (run_dir / "ready").exists():
                    boot_s = time.monotonic() - started
                if on_output is not None:
                    text = _read(run_dir / "output")
                    if len(text) > seen:
                        on_output(text[seen:])
                        seen = len(text)
                if time.monotonic() - started > timeout_s:
                    timed_out = True
                    proc.kill()
                    break
                time.sleep(0.1)
            qemu_out = proc.communicate(timeout=30)[0].decode(errors="replace")
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        wall_s = time.monotonic() - started
        output = _read(run_dir / "output")
        if on_output is not None and len(output) > seen:
            on_output(output[seen:])
        code_text = _read(run_dir / "exitcode").strip()
        guest_error = _read(run_dir / "guest-error").strip() or None
        if proc.returncode not in (0, None) and not timed_out and guest_error is None and not code_text:
            guest_error = f"{QEMU} exited with {proc.returncode}: {qemu_out.strip()[-2000:]}"
        stage_times = {}
        for line in _read(run_dir / "stage-times").splitlines():
            name, _, value = line.partition(" ")
            try:
                stage_times[name] = float(value)
            except ValueError:
                pass
        return GuestResult(
            returncode=int(code_text) if code_text.lstrip("-").isdigit() else None,
            output=output,
            console=_read(run_dir / "console.log"),
            boot_s=boot_s,
            wall_s=wall_s,
            timed_out=timed_out,
            guest_error=guest_error,
            stage_times=stage_times,
            run_dir=run_dir if keep else None,
        )
    finally:
        if not keep:
            shutil.rmtree(run_dir, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.vcan.guest", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="action", required=True)
    prep = sub.add_parser("prepare", help="fetch the kernel package and build the initramfs (cached)")
    prep.add_argument("--refresh", action="store_true", help="fetch the current kernel even if one is cached")
    run = sub.add_parser("run", help="boot the guest and run a command on its vcan0")
    run.add_argument("--timeout", type=float, default=600.0, help="seconds for the whole boot (default 600)")
    run.add_argument("--smp", type=int, default=2, help="guest CPUs (default 2)")
    run.add_argument("--memory", type=int, default=2048, help="guest memory, MiB (default 2048)")
    run.add_argument("--cpu", help=f"QEMU CPU model (default ${CPU_ENV} or {DEFAULT_CPU})")
    run.add_argument("--keep", action="store_true", help="keep the run directory and print its path")
    run.add_argument("--console", action="store_true", help="print the guest's serial console after the run")
    run.add_argument("command", nargs=argparse.REMAINDER, help="-- CMD [ARG...]")
    args = parser.parse_args(argv)
    try:
        if args.action == "prepare":
            img = guest_image.prepare(refresh=args.refresh)
            print(f"kernel {img.kernel} ({img.package}, release {img.release})")
            print(f"initramfs {img.initramfs}")
            return 0
        command = args.command[1:] if args.command[:1] == ["--"] else args.command
        if not command:
            parser.error("run needs a command after --")
        result = run_in_guest(
            command,
            timeout_s=args.timeout,
            smp=args.smp,
            memory_mb=args.memory,
            keep=args.keep,
            cpu=args.cpu,
            on_output=lambda text: (sys.stdout.write(text), sys.stdout.flush()),
        )
    except (guest_image.ImageError, GuestError) as exc:
        print(f"vcan guest: error: {exc}", file=sys.stderr)
        return 125
    if args.console:
        sys.stderr.write(result.console)
    boot = f"{result.boot_s:.1f} s" if result.boot_s is not None else "never"
    print(f"vcan guest: boot {boot}, total {result.wall_s:.1f} s, exit code {result.returncode}", file=sys.stderr)
    if result.run_dir is not None:
        print(f"vcan guest: run directory {result.run_dir}", file=sys.stderr)
    if result.timed_out:
        print("vcan guest: timed out, QEMU killed", file=sys.stderr)
        return 124
    if result.returncode is None:
        print(f"vcan guest: failed: {result.guest_error}", file=sys.stderr)
        if not args.console:
            sys.stderr.write(result.console[-3000:])
        return 125
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
