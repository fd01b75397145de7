"""Paths that a suite or corpus file names (a lab's recordings, a corpus file): they may not climb out
with `..` nor point into the system's own folders, so a suite file shared between labs reads only data
folders. Absolute paths elsewhere (/data/lab/...) are a lab's recordings and are allowed."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from harness.core.errors import ConfigError

SYSTEM_FOLDERS = ("/etc", "/proc", "/sys", "/dev", "/boot", "/root", "/usr", "/bin", "/sbin", "/lib", "/lib64",
                  "/run", "/var/run", "/var/lib", "/var/log")


def _under_system(p: PurePosixPath) -> str | None:
    for s in SYSTEM_FOLDERS:
        if p == PurePosixPath(s) or PurePosixPath(s) in p.parents:
            return s
    return None


def data_path(value: str, base: Path, file: Path, field: str) -> Path:
    """`value` (relative: to `base`, the naming file's folder) as a resolved path, or ConfigError naming
    `file` and `field` when it has a `..` component or leads into a system folder."""
    raw = PurePosixPath(value)
    if ".." in raw.parts:
        raise ConfigError(f"{file}: field '{field}': {value!r} climbs out with '..'; name the folder by an "
                          "absolute path or one below the file's own folder")
    path = Path(value) if raw.is_absolute() else Path(base) / value
    for p in (PurePosixPath(path.absolute()), PurePosixPath(path.resolve())):
        system = _under_system(p)
        if system:
            raise ConfigError(f"{file}: field '{field}': {value!r} leads into the system folder {system}; "
                              "a suite or corpus names data folders only")
    return path.resolve()
