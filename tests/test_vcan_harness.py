"""The vcan harness itself (no vcan0 needed): QEMU command line, guest environment,
module order from the cached Debian kernel, initramfs archive, candump log format."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.vcan import guest, image
from tests.vcan.canutils import Frame, format_candump_line, parse_candump_log


def _fake_image(tmp_path: Path) -> image.GuestImage:
    return image.GuestImage(kernel=tmp_path / "vmlinuz", initramfs=tmp_path / "initrd", release="r", package="p")


def test_qemu_command_line_is_tcg_without_network(tmp_path):
    argv = guest.qemu_argv(_fake_image(tmp_path), tmp_path / "run", smp=2, memory_mb=1024)
    joined = " ".join(argv)
    assert argv[argv.index("-nic") + 1] == "none"
    assert argv[argv.index("-accel") + 1] == "tcg"
    assert "kvm" not in joined.lower()
    assert "-netdev" not in argv and "-net" not in argv
    shares = [argv[i + 1] for i, a in enumerate(argv) if a == "-virtfs"]
    root = next(s for s in shares if "mount_tag=host" in s)
    assert "path=/," in root and "readonly=on" in root
    results = next(s for s in shares if "mount_tag=results" in s)
    assert f"path={tmp_path / 'run'}," in results and "readonly" not in results
    assert f"stabmon.run={tmp_path / 'run'}" in argv[argv.index("-append") + 1]


def test_qemu_refuses_run_directory_the_kernel_command_line_cannot_carry(tmp_path):
    with pytest.raises(guest.GuestError, match="spaces"):
        guest.qemu_argv(_fake_image(tmp_path), tmp_path / "a b", smp=1, memory_mb=512)


def test_guest_environment_passes_only_chosen_variables(monkeypatch):
    monkeypatch.setenv("SOME_TOKEN_FOR_SOMETHING", "x")
    monkeypatch.setenv("CAN_CHANNEL", "vcan0")
    monkeypatch.setenv("STABMON_TIME_SCALE", "12")  # a k chosen on the host overrides the guest's measurement
    env = guest.guest_environment({"EXTRA": "1"})
    assert "SOME_TOKEN_FOR_SOMETHING" not in env and env["STABMON_TIME_SCALE"] == "12"
    assert env["CAN_CHANNEL"] == "vcan0" and env["EXTRA"] == "1"
    assert env[guest.GUEST_ENV] == "1"
    assert env["HOME"].startswith("/tmp")  # the guest's root is read-only
    assert env["PATH"].split(":")[0].endswith("bin") and "/usr/sbin" in env["PATH"].split(":")


def test_command_script_quotes_arguments():
    script = guest._command_script(["echo", "a b", "$HOME", "it's"], Path("/x y"), {"K": "v w"})
    assert "cd '/x y'" in script
    assert "export K='v w'" in script
    assert "exec echo 'a b' '$HOME' 'it'\"'\"'s'" in script


def _read_newc(data: bytes) -> dict[str, tuple[int, bytes, int]]:
    """Independent reader of the newc format: name -> (mode, data, rdev)."""
    entries, pos = {}, 0
    while True:
        assert data[pos : pos + 6] == b"070701"
        fields = [int(data[pos + 6 + 8 * i : pos + 14 + 8 * i], 16) for i in range(13)]
        mode, size, rmaj, rmin, namesize = fields[1], fields[6], fields[9], fields[10], fields[11]
        name = data[pos + 110 : pos + 110 + namesize - 1].decode()
        pos += 110 + namesize
        pos += -pos % 4
        body = data[pos : pos + size]
        pos += size
        pos += -pos % 4
        if name == "TRAILER!!!":
            return entries
        entries[name] = (mode, body, (rmaj << 8) | rmin)


def test_cpio_newc_round_trip():
    blob = image._cpio_newc([("dir", 0o40755, b"", 0), ("dir/f", 0o100644, b"abc", 0), ("dev/console", 0o20600, b"", (5 << 8) | 1)])
    entries = _read_newc(blob)
    assert entries["dir/f"] == (0o100644, b"abc", 0)
    assert entries["dev/console"] == (0o20600, b"", (5 << 8) | 1)
    assert entries["dir"][0] == 0o40755
    assert len(blob) % 4 == 0


def test_module_load_order_of_the_cached_kernel_puts_dependencies_first():
    img = image.cached_image()
    if img is None:
        pytest.skip(f"no guest image cached in {image.cache_dir()} (bash tests/vcan/ci_setup.sh prepares it)")
    kernel_dir = img.kernel.parent
    order = (kernel_dir / "load-order").read_text().split()
    position = {name: i for i, name in enumerate(order)}
    for name in order:
        info = image._modinfo((kernel_dir / "modules" / f"{name}.ko").read_bytes())
        assert info["name"].replace("-", "_") == name
        for dep in filter(None, info.get("depends", "").split(",")):
            assert position[dep.replace("-", "_")] < position[name], f"{dep} must load before {name}"
    for root in image.ROOT_MODULES:
        assert root in position
    initramfs = _read_newc(img.initramfs.read_bytes())
    assert initramfs["etc/modules-load-order"][1].decode().split() == order
    assert initramfs["init"][1] == image.INIT_SCRIPT.read_bytes()
    assert initramfs["dev/console"][2] == (5 << 8) | 1


def test_candump_log_lines_round_trip():
    frames = [
        Frame(1.5, "vcan0", 0x080, bytes.fromhex("0011223344556677"), False),
        Frame(2.000001, "vcan0", 0x1ABCDE12, b"", True),
        Frame(3.25, "can1", 0x123, b"", False, remote=True),
    ]
    text = "\n".join(format_candump_line(f) for f in frames) + "\nDROPCOUNT: ignored\n(4.0) vcan0 12#01##"
    parsed = parse_candump_log(text)
    assert parsed[:3] == frames
    assert format_candump_line(frames[1]) == "(2.000001) vcan0 1ABCDE12#"


def test_a_working_directory_under_a_guest_tmpfs_gets_its_own_share(tmp_path):
    """A checkout under /tmp is hidden in the guest by its tmpfs on /tmp, so
    the working directory is shared read-only and mounted at its own path."""
    assert guest.hidden_by_guest_tmpfs(Path("/tmp/ci-clone"))
    assert guest.hidden_by_guest_tmpfs(Path("/run/user/0/x"))
    assert not guest.hidden_by_guest_tmpfs(Path("/work/main"))
    assert not guest.hidden_by_guest_tmpfs(Path("/tmpfoo/x"))
    work = Path("/tmp/ci-clone")
    argv = guest.qemu_argv(_fake_image(tmp_path), tmp_path / "run", smp=2, memory_mb=1024, work=work)
    shares = [argv[i + 1] for i, a in enumerate(argv) if a == "-virtfs"]
    assert any(s.startswith(f"local,path={work},mount_tag=work,") and "readonly=on" in s for s in shares)
    assert f"stabmon.work={work}" in argv[argv.index("-append") + 1]
    plain = guest.qemu_argv(_fake_image(tmp_path), tmp_path / "run", smp=2, memory_mb=1024)
    assert not any("mount_tag=work" in a for a in plain)


def _result(**kw) -> guest.GuestResult:
    base = dict(returncode=None, output="", console="", boot_s=None, wall_s=1.0, timed_out=False, guest_error="qemu exited with -11")
    base.update(kw)
    return guest.GuestResult(**base)


def test_a_qemu_crash_during_boot_is_booted_again(monkeypatch):
    results = [_result(), _result(returncode=0, boot_s=8.0, guest_error=None)]
    calls = []
    monkeypatch.setattr(guest, "run_once", lambda argv, **kw: calls.append(argv) or results[len(calls) - 1])
    res = guest.run_in_guest(["true"])
    assert res.ok and res.boot_attempts == 2 and len(calls) == 2


def test_a_failing_command_or_a_timeout_is_not_run_again(monkeypatch):
    for outcome in (_result(returncode=1, boot_s=8.0, guest_error=None), _result(boot_s=8.0, timed_out=True)):
        calls = []
        monkeypatch.setattr(guest, "run_once", lambda argv, **kw: calls.append(argv) or outcome)
        res = guest.run_in_guest(["false"])
        assert len(calls) == 1 and res.boot_attempts == 1 and not res.ok


def test_crashing_boots_give_up_after_the_allowed_attempts(monkeypatch):
    calls = []
    monkeypatch.setattr(guest, "run_once", lambda argv, **kw: calls.append(argv) or _result())
    res = guest.run_in_guest(["true"], boot_attempts=3)
    assert len(calls) == 3 and res.returncode is None and res.guest_error


def test_guest_and_warm_up_compile_numba_for_the_same_portable_cpu(tmp_path):
    import os
    import subprocess
    import sys

    from tests.vcan import warm

    env = warm.numba_env(tmp_path)
    assert env["NUMBA_CACHE_DIR"] == str(tmp_path)
    assert warm.WARM_LOG.is_file(), "the warm-up replays a log of replay/"
    # numba keys its cache on (triple, CPU name, CPU features): with these settings
    # the key names no feature of the machine, so host and emulated guest share it
    probe = "from numba.core.registry import cpu_target as t; print(repr(t.target_context.codegen().magic_tuple()))"
    out = subprocess.run([sys.executable, "-c", probe], env={**os.environ, **env}, capture_output=True, text=True, check=True)
    triple, cpu_name, features = eval(out.stdout)
    assert cpu_name == "generic" and features == "", out.stdout


def test_qemu_cpu_model_is_selectable(tmp_path):
    argv = guest.qemu_argv(_fake_image(tmp_path), tmp_path / "run", smp=2, memory_mb=1024, cpu="Westmere")
    assert argv[argv.index("-cpu") + 1] == "Westmere"
    assert guest.qemu_argv(_fake_image(tmp_path), tmp_path / "run", smp=2, memory_mb=1024)[argv.index("-cpu") + 1] == "max"


def test_vcan_daemon_runs_with_the_systemd_unit_s_scheduling():
    import re

    from tests.vcan import daemon

    unit = (daemon.REPO / "config" / "systemd" / "stabmon.service").read_text()
    assert re.search(r"^CPUSchedulingPolicy=fifo$", unit, re.M)
    assert int(re.search(r"^CPUSchedulingPriority=(\d+)$", unit, re.M).group(1)) == daemon.RT_PRIORITY
    argv = daemon.DaemonProcess.__init__.__code__.co_consts
    assert "--rt-priority" in argv


def test_guest_time_scale_from_its_speed_with_a_floor(monkeypatch):
    from monitor.timescale import ENV
    from tests.vcan import speed

    ref = speed.REALTIME_BENCH_S
    assert speed.choose_scale(0.0) == speed.K_FLOOR  # a fast (or KVM) guest still gets the floor
    assert speed.choose_scale(ref * speed.K_FLOOR) == speed.K_FLOOR
    assert speed.choose_scale(ref * (speed.K_FLOOR + 0.2)) == speed.K_FLOOR + 0.5  # slower: larger k, up to 0.5
    assert speed.choose_scale(ref * 9.0) == 9.0
    assert speed.choose_scale(ref * 20) > speed.choose_scale(ref * 10)
    # a k given in the environment is kept; else the measurement sets it for the processes the tests start
    env = {ENV: "7"}
    assert speed.apply_in_guest(env).k == 7.0 and env[ENV] == "7"
    monkeypatch.setattr(speed, "measure", lambda runs=speed.RUNS: ref * 6.1)
    env = {}
    choice = speed.apply_in_guest(env)
    assert choice.k == 6.5 and env[ENV] == "6.5" and choice.bench_s == ref * 6.1
    assert "6.5" in choice.describe() and "measured" in choice.describe()
    assert speed.fixed_work(1000) == speed.fixed_work(1000)  # the same work every time


def test_late_frames_are_the_bus_s_gaps_beyond_the_timeout_that_the_log_did_not_have():
    from tests.vcan.daemon import late_frames

    def frames(times_and_ids):
        return [Frame(t=t, channel="vcan0", can_id=i, data=b"", extended=False) for t, i in times_and_ids]

    timeouts = {0x100: 0.03, 0x200: 0.04}
    # the log: 0x100 every 10 ms, 0x200 every 20 ms but with a 60 ms gap of its own at 0.1 s
    log = sorted([(0.01 * n, 0x100) for n in range(30)]
                 + [(0.02 * n, 0x200) for n in range(6)] + [(0.16, 0x200), (0.18, 0x200)])
    played = frames(log)
    assert late_frames(played, frames(log), timeouts) == []  # a faithful bus, and the log's own gap is not the bus's
    # the bus stalls 45 ms before the frame at 0.15 s: everything from 0.15 s on is 45 ms late
    stalled = frames([(t + (0.045 if t >= 0.15 - 1e-9 else 0.0), i) for t, i in log])
    late = late_frames(played, stalled, timeouts)
    assert [(f.can_id, round(f.t, 3)) for f in late] == [(0x100, 0.195)]  # 0x200's gap was the log's (0.06 s > 0.04)
    assert late[0].gap_s == pytest.approx(0.055) and late[0].log_gap_s == pytest.approx(0.01)
    assert "0x100" in late[0].describe() and "timeout 30 ms" in late[0].describe()
    # an ID without a timeout is never late
    assert late_frames(played, stalled, {0x200: 0.04}) == []


def test_late_frames_take_the_daemon_s_timeouts_while_active_from_the_default_config():
    from monitor.busio.mapping import active_timeout
    from monitor.config.loader import default_config_path, load_config_and_mapping
    from tests.vcan.daemon import supervision_timeouts

    timeouts = supervision_timeouts()
    _, mapping = load_config_and_mapping(default_config_path())
    assert set(timeouts) == {spec.frame_id for spec in mapping.messages.values()}
    for spec in mapping.messages.values():
        assert 0 < timeouts[spec.frame_id] <= spec.timeout_s
        if spec.period_s is not None and spec.long_timeout_reason is None:
            assert timeouts[spec.frame_id] == pytest.approx(active_timeout(spec.timeout_s, spec.period_s, 0.01, None))


def test_a_drive_judged_wrong_is_played_again_only_when_the_bus_was_not_faithful():
    from dataclasses import dataclass

    from tests.vcan.daemon import Unexcused, Unfaithful, judged_attempts

    @dataclass
    class Run:
        n: int
        ok: bool  # what the judge finds
        clean: bool  # the bus carried it faithfully

        def faithful(self) -> bool:
            return self.clean

        def describe(self) -> str:
            return f"run {self.n}"

    def judge(run: Run) -> None:
        assert run.ok, f"wrong decision in run {run.n}\nmore text"

    def plays(*runs):
        played = []

        def play(n):
            played.append(n)
            return Run(n, *runs[n - 1])

        return play, played

    # judged right at once: one drive, nothing discarded, even on an unfaithful bus
    play, played = plays((True, False))
    assert judged_attempts(play, judge, 3)[1] == [] and played == [1]
    # judged wrong on a faithful bus: the daemon's error, raised at once
    play, played = plays((False, True), (True, True))
    with pytest.raises(AssertionError, match="wrong decision in run 1") as info:
        judged_attempts(play, judge, 3)
    assert not isinstance(info.value, Unfaithful) and played == [1]
    # wrong on an unfaithful bus, then right: the second counts, the first is accounted for
    play, played = plays((False, False), (True, True))
    run, discarded = judged_attempts(play, judge, 3)
    assert run.n == 2 and played == [1, 2] and discarded == ["attempt 1: run 1; judged: wrong decision in run 1"]
    # wrong, unfaithful, then wrong on a faithful bus: that error
    play, played = plays((False, False), (False, True))
    with pytest.raises(AssertionError, match="run 2"):
        judged_attempts(play, judge, 3)
    # an error no bus fault excuses: raised at once, faithful bus or not
    def strict(run: Run) -> None:
        if not run.ok:
            raise Unexcused(f"late ABORT in run {run.n}")

    play, played = plays((False, False), (True, True))
    with pytest.raises(Unexcused, match="run 1"):
        judged_attempts(play, strict, 3)
    assert played == [1]
    # never faithful: Unfaithful after the allowed attempts, naming each
    play, played = plays((False, False), (False, False), (False, False), (True, True))
    with pytest.raises(Unfaithful) as info:
        judged_attempts(play, judge, 3)
    assert played == [1, 2, 3] and len(info.value.accounts) == 3 and "run 3" in str(info.value)
