"""Checks of user input that every front end shares. Each raises one of the project's exceptions
(``mpo.errors``; the CLI turns them into exit status 2) with a message naming the file, key or row and
the fix, before any work starts:

- ``path_name``/``child_path``: a name that becomes a folder or file name (run names, judge names,
  generator names) is one plain path component, so nothing is written outside the output folder;
- ``existing_file``, ``read_text``, ``check_utf8``: a file that must exist, be a file (not a folder)
  and be UTF-8 text;
- ``check_range``: numbers inside their range;
- ``first_non_finite``: where nested data (a recipe, an objective file) holds a NaN or an infinity.

Imports only the standard library and ``mpo.errors``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Mapping

from .errors import ConfigError, FileFormatError, InputError

_BAD_NAME_CHARS = re.compile(r"[\x00-\x1f/\\]")


# -- names that become paths ----------------------------------------------------------------------------


def path_name(name, what: str, fix: str = "") -> str:
    """``name`` if it is one plain path component (no '/', '\\', '..', leading '.', control characters)."""
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{what}: expected a non-empty name, got {name!r}{'; ' + fix if fix else ''}")
    if name != name.strip() or name.startswith(".") or _BAD_NAME_CHARS.search(name) or len(name) > 200:
        raise ConfigError(f"{what}: {name!r} names a file or folder, so it must be a single plain name (letters, "
                          f"digits, '_', '-', '.', '+', not starting with '.', no '/' or '\\', at most 200 characters)"
                          f"{'; ' + fix if fix else ''}")
    return name


def child_path(folder, name, what: str, fix: str = "") -> Path:
    """``folder/name`` after ``path_name(name)``; it resolves inside ``folder`` (checked)."""
    path_name(name, what, fix)
    folder = Path(folder)
    child = folder / name
    if os.path.commonpath([folder.resolve(), child.resolve()]) != str(folder.resolve()):
        raise ConfigError(f"{what}: {name!r} would write outside {folder}{'; ' + fix if fix else ''}")
    return child


# -- files ---------------------------------------------------------------------------------------------


def existing_file(path, what: str) -> Path:
    """``path`` as a Path if it is a readable file; a folder or a missing file is an InputError."""
    p = Path(path).expanduser()
    if p.is_dir():
        raise InputError(f"{what}: {path} is a folder, expected a file; pass the file inside it")
    if not p.exists():
        raise InputError(f"{what}: {path}: no such file")
    if not os.access(p, os.R_OK):
        raise InputError(f"{what}: {path}: not readable (check its permissions)")
    return p


def read_text(path, what: str) -> str:
    """The UTF-8 text of a file (missing, a folder or another encoding: a clear error naming it)."""
    p = existing_file(path, what)
    data = p.read_bytes()
    try:
        return data.decode("utf-8-sig" if data.startswith(b"\xef\xbb\xbf") else "utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise FileFormatError(f"{what}: {path}: not UTF-8 text (byte 0x{data[e.start]:02x} at line {line}); save the "
                              f"file as UTF-8 (e.g. iconv -f latin1 -t utf-8 {p.name} > {p.stem}.utf8{p.suffix})") from None


def check_utf8(path, what: str) -> None:
    """Refuse a text file that is not UTF-8 (read in blocks; large files stay out of memory)."""
    p = existing_file(path, what)
    import codecs

    dec = codecs.getincrementaldecoder("utf-8")()
    line = 1
    with open(p, "rb") as f:
        while True:
            block = f.read(1 << 20)
            try:
                dec.decode(block, final=not block)
            except UnicodeDecodeError as e:
                line += block[: e.start].count(b"\n")
                raise FileFormatError(f"{what}: {path}: not UTF-8 text (byte 0x{block[e.start]:02x} near line {line}); "
                                      f"save the file as UTF-8") from None
            if not block:
                return
            line += block.count(b"\n")


# -- numbers -------------------------------------------------------------------------------------------


def check_range(value, option: str, low=None, high=None, low_open: bool = False, high_open: bool = False,
                allow_none: bool = True):
    """``value`` if it is a finite number inside [low, high] (open ends on request); else a ConfigError."""
    if value is None and allow_none:
        return value
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        lo = "" if low is None else f"{'>' if low_open else '>='} {low}"
        hi = "" if high is None else f"{'<' if high_open else '<='} {high}"
        raise ConfigError(f"{option}: expected a finite number {' and '.join(x for x in (lo, hi) if x)}, got {value!r}")
    return value


def first_non_finite(data, where: str = ""):
    """The key path of the first NaN or infinite number in nested data, or None."""
    if isinstance(data, float) and not math.isfinite(data):
        return where or "recipe"
    items = data.items() if isinstance(data, Mapping) else enumerate(data) if isinstance(data, list) else ()
    for k, v in items:
        found = first_non_finite(v, f"{where}.{k}" if where else str(k))
        if found:
            return found
    return None
