"""The QEMU guest image: a Debian kernel plus a small busybox initramfs, cached.

Everything comes from Debian packages: the kernel and its modules from the
versioned ``linux-image-*`` package that ``linux-image-amd64`` depends on
(``apt-get download`` + ``dpkg-deb -x``), the shell from ``busybox-static``.
Only the kernel image and the handful of modules the guest loads are kept in
the cache; the initramfs (newc cpio, written here so no root and no cpio
binary are needed) holds busybox, those modules in dependency order and the
guest's ``/init`` (``init.sh`` beside this file).

Cache layout (``cache_dir()``)::

    kernel-<release>/vmlinuz            the kernel image
    kernel-<release>/modules/<name>.ko  uncompressed modules
    kernel-<release>/load-order         module names, dependencies first
    kernel-<release>/package            "<package> <version>" it came from
    current                             name of the kernel-<release> dir in use
    initramfs-<release>-<hash>.cpio     rebuilt when init.sh or busybox change
    runs/<id>/                          the guest's writable share per run
"""

from __future__ import annotations

import contextlib
import fcntl
import gzip
import hashlib
import lzma
import os
import re
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

#: the meta package whose dependency names the real, versioned kernel package
KERNEL_META_PACKAGE = "linux-image-amd64"

#: modules the guest needs directly; their dependencies are resolved from
#: each module's ``.modinfo`` ``depends=`` entry (virtio_ring before virtio,
#: the virtio_pci_*_dev helpers before virtio_pci, netfs and fscache before 9p,
#: can before can-raw/can-bcm, can-dev before vcan on Debian's 6.1 kernel)
ROOT_MODULES = ("virtio_pci", "9pnet_virtio", "9p", "can_raw", "can_bcm", "vcan")

BUSYBOX = Path("/bin/busybox")
INIT_SCRIPT = Path(__file__).with_name("init.sh")


class ImageError(RuntimeError):
    """The guest image cannot be prepared (missing tool, package or module)."""


@dataclass(frozen=True)
class GuestImage:
    """A prepared guest: kernel image, initramfs and the kernel release."""

    kernel: Path
    initramfs: Path
    release: str
    package: str


def cache_dir() -> Path:
    """``$STABMON_VCAN_CACHE``, else ``$XDG_CACHE_HOME/stabmon/vcan-guest``, else ``~/.cache/...``.

    Outside the repository so that fresh clones (CI) reuse one download.
    """
    explicit = os.environ.get("STABMON_VCAN_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "stabmon" / "vcan-guest"


@contextlib.contextmanager
def _locked(directory: Path):
    """Exclusive lock so two test sessions do not prepare the cache at once."""
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _run(argv: list[str], cwd: Path | None = None) -> str:
    try:
        proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, check=False)
    except FileNotFoundError as exc:
        raise ImageError(f"{argv[0]} not found ({exc}); install it with apt-get") from None
    if proc.returncode != 0:
        raise ImageError(f"{' '.join(argv)} failed with exit code {proc.returncode}: {proc.stderr.strip()}")
    return proc.stdout


def resolve_kernel_package() -> str:
    """Name of the versioned kernel package ``linux-image-amd64`` depends on (from apt's lists)."""
    out = _run(["apt-cache", "depends", "--no-recommends", "--no-suggests", KERNEL_META_PACKAGE])
    found = re.findall(r"Depends:\s*(linux-image-\S+)", out)
    if not found:
        raise ImageError(
            f"apt-cache knows no dependency of {KERNEL_META_PACKAGE} (output: {out.strip()!r}); run apt-get update"
        )
    return found[0]


# --- kernel modules -------------------------------------------------------


def _modinfo(data: bytes) -> dict[str, str]:
    """Key/value strings of an ELF64 kernel module's ``.modinfo`` section."""
    if data[:4] != b"\x7fELF" or data[4] != 2:
        raise ImageError("not an ELF64 kernel module")
    endian = "<" if data[5] == 1 else ">"
    (shoff,) = struct.unpack_from(endian + "Q", data, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from(endian + "HHH", data, 0x3A)

    def section(index: int) -> tuple[int, int, int]:
        name, _type, _flags, _addr, offset, size = struct.unpack_from(
            endian + "IIQQQQ", data, shoff + index * shentsize
        )
        return name, offset, size

    _, names_off, _ = section(shstrndx)
    for index in range(shnum):
        name, offset, size = section(index)
        end = data.index(b"\0", names_off + name)
        if data[names_off + name : end] == b".modinfo":
            info: dict[str, str] = {}
            for entry in data[offset : offset + size].split(b"\0"):
                key, sep, value = entry.partition(b"=")
                if sep:
                    info.setdefault(key.decode(), value.decode(errors="replace"))
            return info
    raise ImageError("kernel module has no .modinfo section")


def _read_module(path: Path) -> bytes:
    """Module bytes, decompressed (.ko, .ko.xz, .ko.gz, .ko.zst)."""
    if path.name.endswith(".ko.xz"):
        return lzma.decompress(path.read_bytes())
    if path.name.endswith(".ko.gz"):
        return gzip.decompress(path.read_bytes())
    if path.name.endswith(".ko.zst"):
        return subprocess.run(["zstd", "-dc", str(path)], capture_output=True, check=True).stdout
    return path.read_bytes()


def _norm(name: str) -> str:
    return name.replace("-", "_")


def module_load_order(modules_root: Path, wanted: tuple[str, ...] = ROOT_MODULES) -> list[tuple[str, bytes]]:
    """``(name, uncompressed .ko bytes)`` for ``wanted`` and their dependencies, dependencies first.

    Modules built into the kernel (``modules.builtin``) are left out.
    """
    files = {}
    for path in modules_root.rglob("*.ko*"):
        if re.search(r"\.ko(\.xz|\.gz|\.zst)?$", path.name):
            files[_norm(path.name.split(".ko")[0])] = path
    builtin_file = modules_root / "modules.builtin"
    builtin = set()
    if builtin_file.exists():
        builtin = {_norm(Path(line).name.split(".ko")[0]) for line in builtin_file.read_text().split()}
    order: list[tuple[str, bytes]] = []
    state: dict[str, str] = {}

    def visit(name: str, chain: tuple[str, ...]) -> None:
        name = _norm(name)
        if state.get(name) == "done" or (name in builtin and name not in files):
            return
        if state.get(name) == "visiting":
            raise ImageError(f"module dependency cycle: {' -> '.join(chain + (name,))}")
        if name not in files:
            raise ImageError(f"kernel module {name} (needed by {' -> '.join(chain) or 'the guest'}) not in {modules_root}")
        state[name] = "visiting"
        data = _read_module(files[name])
        for dep in filter(None, _modinfo(data).get("depends", "").split(",")):
            visit(dep, chain + (name,))
        state[name] = "done"
        order.append((name, data))

    for name in wanted:
        visit(name, ())
    return order


def _fetch_kernel(package: str, dest: Path) -> None:
    """Download and unpack ``package``; keep vmlinuz and the needed modules in ``dest``."""
    with tempfile.TemporaryDirectory(prefix="vcan-kernel-", dir=dest.parent) as tmp:
        work = Path(tmp)
        _run(["apt-get", "download", package], cwd=work)
        debs = sorted(work.glob("*.deb"))
        if not debs:
            raise ImageError(f"apt-get download {package} produced no .deb")
        version = _run(["dpkg-deb", "-f", str(debs[0]), "Version"]).strip()
        tree = work / "tree"
        _run(["dpkg-deb", "-x", str(debs[0]), str(tree)])
        kernels = sorted((tree / "boot").glob("vmlinuz-*"))
        module_dirs = sorted(p for base in ("lib/modules", "usr/lib/modules") for p in (tree / base).glob("*"))
        if not kernels or not module_dirs:
            raise ImageError(f"{debs[0].name} holds no boot/vmlinuz-* or lib/modules/*")
        staging = work / "staging"
        (staging / "modules").mkdir(parents=True)
        shutil.copy2(kernels[0], staging / "vmlinuz")
        order = module_load_order(module_dirs[0])
        for name, data in order:
            (staging / "modules" / f"{name}.ko").write_bytes(data)
        (staging / "load-order").write_text("".join(f"{name}\n" for name, _ in order))
        (staging / "package").write_text(f"{package} {version}\n")
        (staging / "release").write_text(module_dirs[0].name + "\n")
        staging.rename(dest)


def _cpio_newc(entries: list[tuple[str, int, bytes, int]]) -> bytes:
    """A newc cpio archive of ``(path, mode, data, rdev)`` entries (rdev = major<<8|minor)."""
    out = bytearray()
    for ino, (name, mode, data, rdev) in enumerate(entries + [("TRAILER!!!", 0, b"", 0)], start=1):
        encoded = name.encode() + b"\0"
        fields = (ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev >> 8, rdev & 0xFF, len(encoded), 0)
        out += b"070701" + b"".join(b"%08X" % field for field in fields)
        out += encoded + b"\0" * (-(110 + len(encoded)) % 4)
        out += data + b"\0" * (-len(data) % 4)
    return bytes(out)


def _statically_linked(path: Path) -> bool:
    """True if the ELF64 executable has no program interpreter (PT_INTERP)."""
    data = path.read_bytes()[:65536]
    endian = "<" if data[5] == 1 else ">"
    (phoff,) = struct.unpack_from(endian + "Q", data, 0x20)
    phentsize, phnum = struct.unpack_from(endian + "HH", data, 0x36)
    return all(struct.unpack_from(endian + "I", data, phoff + i * phentsize)[0] != 3 for i in range(phnum))


def _build_initramfs(kernel_dir: Path, dest: Path) -> None:
    if not BUSYBOX.exists() or not _statically_linked(BUSYBOX):
        raise ImageError(f"no statically linked {BUSYBOX}; apt-get install busybox-static")
    entries: list[tuple[str, int, bytes, int]] = [
        (d, 0o40755, b"", 0) for d in ("bin", "dev", "etc", "lib", "lib/modules", "newroot", "proc", "sys")
    ]
    entries.append(("dev/console", 0o20600, b"", (5 << 8) | 1))
    entries.append(("bin/busybox", 0o100755, BUSYBOX.read_bytes(), 0))
    entries.append(("init", 0o100755, INIT_SCRIPT.read_bytes(), 0))
    order = (kernel_dir / "load-order").read_text().split()
    entries.append(("etc/modules-load-order", 0o100644, ("\n".join(order) + "\n").encode(), 0))
    for name in order:
        entries.append((f"lib/modules/{name}.ko", 0o100644, (kernel_dir / "modules" / f"{name}.ko").read_bytes(), 0))
    tmp = dest.with_suffix(".tmp")
    tmp.write_bytes(_cpio_newc(entries))
    tmp.rename(dest)


def _initramfs_key() -> str:
    digest = hashlib.sha256()
    for path in (INIT_SCRIPT, BUSYBOX, Path(__file__)):
        digest.update(path.read_bytes() if path.exists() else b"")
    return digest.hexdigest()[:12]


def cached_image() -> GuestImage | None:
    """The newest prepared image in the cache, without network or apt, or None."""
    base = cache_dir()
    current = base / "current"
    if not current.exists():
        return None
    kernel_dir = base / current.read_text().strip()
    if not (kernel_dir / "load-order").exists():
        return None
    initramfs = base / f"initramfs-{kernel_dir.name[7:]}-{_initramfs_key()}.cpio"
    if not initramfs.exists():
        return None
    return GuestImage(
        kernel=kernel_dir / "vmlinuz",
        initramfs=initramfs,
        release=(kernel_dir / "release").read_text().strip(),
        package=(kernel_dir / "package").read_text().strip(),
    )


def prepare(refresh: bool = False) -> GuestImage:
    """Return a ready guest image, fetching the kernel package only when none is cached.

    ``refresh`` re-resolves ``linux-image-amd64`` and fetches its current kernel.
    """
    base = cache_dir()
    with _locked(base):
        current = base / "current"
        kernel_dir = base / current.read_text().strip() if current.exists() else None
        if refresh or kernel_dir is None or not (kernel_dir / "load-order").exists():
            package = resolve_kernel_package()
            kernel_dir = base / f"kernel-{package.removeprefix('linux-image-')}"
            if not (kernel_dir / "load-order").exists():
                if kernel_dir.exists():
                    shutil.rmtree(kernel_dir)
                _fetch_kernel(package, kernel_dir)
            current.write_text(kernel_dir.name + "\n")
        initramfs = base / f"initramfs-{kernel_dir.name[7:]}-{_initramfs_key()}.cpio"
        if not initramfs.exists():
            for stale in base.glob(f"initramfs-{kernel_dir.name[7:]}-*.cpio"):
                stale.unlink()
            _build_initramfs(kernel_dir, initramfs)
    image = cached_image()
    if image is None or image.initramfs != initramfs:
        raise ImageError(f"guest image in {base} incomplete after preparing")
    return image
