"""Files. Writing so that nothing already written is lost: every p3 file (episodes, checkpoints, results,
pictures) is written into a temporary file beside its destination and renamed over it. Reading the
grid files of sweeps and benchmarks (TOML), with one error for every way one can be unreadable."""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write", "read_grid_file"]


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Writes through `write(tmp)` into a temporary file beside `path`, then renames it over `path`. A
    failing `write` leaves `path` as it was and no temporary file behind. The file gets the mode of the
    one it replaces, or what a plain write would give a new one (the umask's)."""
    path = Path(path)
    mode = path.stat().st_mode & 0o7777 if path.exists() else None
    while True:  # created as open() creates files (0666 less the umask), not mkstemp's private 0600
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        write(Path(tmp))
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_grid_file(path: Path, known: dict[str, str], error: type[Exception]) -> dict:
    """A grid file's TOML table, its keys all among `known` (key -> what it must be); a missing or
    unreadable file, invalid TOML or an unknown key raises `error` naming the file."""
    import tomllib

    try:
        raw = tomllib.loads(path.read_text())
    except OSError as e:
        raise error(f"{path}: cannot read the grid file ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise error(f"{path}: not valid TOML ({e})") from None
    unknown = set(raw) - set(known)
    if unknown:
        raise error(f"{path}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
    return raw
