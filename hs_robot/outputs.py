"""What runs and benchmarks write: checked paths, atomic files, JSON, machine information.

Output paths are checked up front, files are written atomically and each output on its own,
and every benchmark says where its figures were measured (:func:`machine_info`).

Every output path (report, recording, plot, video, benchmark JSON, experiment folder) is checked
before anything runs (:func:`check_output_path`, :func:`check_output_dir`): not empty, not a
folder, not under a regular file, in a folder where files can be created, in a supported format.
Every output file is then written to a temporary file in its own folder and renamed over the
target, so a reader (or a run interrupted half-way) never sees half a file; a device such as
``/dev/null`` is written directly. :class:`OutputResults` writes several outputs so that one that
fails (a full disk) costs none of the others.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
import platform
import stat
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from hs_robot.errors import ConfigError

log = logging.getLogger(__name__)

#: Formats of the outputs, by suffix.
JSON_SUFFIXES = (".json",)
NPZ_SUFFIXES = (".npz",)
VIDEO_SUFFIXES = (".mp4", ".gif")

# The process's umask, read once (reading it means setting it): temporary files are created
# private (0600), and the finished file gets the mode a plain open() would have given it.
_UMASK = os.umask(0o022)
os.umask(_UMASK)
#: The mode a plain ``open()`` gives a new file here (what finished outputs get).
FILE_MODE = 0o666 & ~_UMASK


def plot_suffixes() -> tuple[str, ...]:
    """The figure formats matplotlib writes (``.png``, ``.svg``, ``.pdf`` ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(f".{k}" for k in sorted(FigureCanvasBase.get_supported_filetypes()))


def _special(p: Path) -> bool:
    """True for an existing file that is neither regular nor a folder (``/dev/null``, a FIFO).

    Such a file is written in place, since it cannot be replaced by a rename.
    """
    try:
        mode = p.stat().st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def check_output_path(path: str | Path, source: str, field: str,
                      suffixes: Sequence[str] | None = None) -> Path:
    """Refuse an output file that could not be written, before anything runs; writes nothing.

    Refused (ConfigError naming ``source`` and ``field``): an empty name, a name ending in a
    separator, an existing folder, a path under a regular file, a folder where files cannot be
    created (read-only, no permission), a suffix not in ``suffixes`` (None: any). An existing
    device or FIFO (``/dev/null``) is accepted whatever its name if it is writable.
    """
    text = os.fspath(path)
    if not text:
        raise ConfigError(source, field, "is empty; give a file name")
    if text.endswith(("/", os.sep)):
        raise ConfigError(source, field, f"{text!r} names a folder; give a file name")
    p = Path(text)
    try:
        if p.is_dir():
            raise ConfigError(source, field, f"{text!r} is a folder; give a file name")
        if _special(p):
            if not os.access(p, os.W_OK):
                raise ConfigError(source, field, f"{text!r} is not writable")
            return p
    except OSError as exc:
        raise ConfigError(source, field, f"{text!r}: {exc.strerror or exc}") from None
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise ConfigError(source, field, f"{text!r}: unsupported format "
                          f"{p.suffix or '(no suffix)'}; use {', '.join(suffixes)}")
    _check_folder(p.parent, source, field, text)
    return p


def check_output_dir(path: str | Path, source: str, field: str) -> Path:
    """Refuse an output folder that could not be created or written into; writes nothing.

    The checks are those of :func:`check_output_path` for the folder itself.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ConfigError: naming ``source`` and ``field``, for an empty name or a folder that cannot
            be created or written into.
    """
    text = os.fspath(path)
    if not text:
        raise ConfigError(source, field, "is empty; give a folder name")
    p = Path(text)
    _check_folder(p, source, field, text)
    return p


def _check_folder(folder: Path, source: str, field: str, text: str) -> None:
    """Check that files can be created in the nearest existing folder of ``folder``.

    The nearest existing folder (``folder`` itself included) must be a folder in which files
    (and so sub-folders) can be created: probed by creating and removing a temporary file.
    """
    d = folder
    try:
        while not d.exists() and not d.is_symlink() and d != d.parent:
            d = d.parent
        if not d.is_dir():
            what = "a file" if d.exists() else "a broken link"
            raise ConfigError(source, field, f"{text!r}: {str(d)!r} is {what}, not a folder")
        fd, probe = tempfile.mkstemp(dir=d, prefix=".hs-robot-probe-", suffix=".tmp")
    except OSError as exc:
        raise ConfigError(source, field, f"{text!r}: cannot create files in {str(d)!r}: "
                          f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Create ``path`` (and its folder) with what ``write`` writes into the open binary file.

    The file appears complete or not at all: ``write`` fills a temporary file in the same
    folder, which then replaces ``path`` (``os.replace``, atomic on POSIX and Windows). A link is
    followed (the file it points to is replaced, the link kept); a device or FIFO is written in
    place.
    """
    p = Path(path)
    if p.is_symlink():
        p = Path(os.path.realpath(p))
    if _special(p):
        with open(p, "wb") as fh:
            write(fh)
        return p
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda fh: fh.write(data))


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, inf; numpy's too) replaced by None.

    JSON has no NaN or infinity; a report says "not measured" as null. Dicts, lists and tuples
    are copied recursively (tuples become lists); other values pass through.
    """
    if isinstance(obj, numbers.Real) and not isinstance(obj, numbers.Integral):
        f = float(obj)  # float, numpy's floats
        return f if math.isfinite(f) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def write_json(path: str | Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically."""
    return write_text(path, json.dumps(data, indent=2) + "\n")


@dataclass
class OutputResults:
    """Several outputs written one by one: a failure is noted and costs none of the others.

    Attributes:
        written: name -> path of each output written.
        failed: name -> why it was not written.
    """

    written: dict[str, Path] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)

    def write(self, name: str, path: str | Path | None, write: Callable[[Path], Any]) -> None:
        """Write output ``name`` to ``path`` with ``write(path)`` (None: not asked for)."""
        if path is None:
            return
        try:
            write(Path(path))
        except Exception as exc:  # any failure of one output (OSError, a library's ValueError)
            self.failed[name] = failure_text(exc)
            log.debug("%s not written", name, exc_info=exc)
        else:
            self.written[name] = Path(path)

    def merge(self, other: OutputResults) -> None:
        """Add ``other``'s results (later outputs, e.g. a backend's video)."""
        self.written.update(other.written)
        self.failed.update(other.failed)


def failure_text(exc: BaseException) -> str:
    """Why a write failed, in a line (``No space left on device``)."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return str(exc) or type(exc).__name__


def machine_info() -> dict[str, Any]:
    """Where figures were measured: CPU model, usable cores, interpreter and numpy versions."""
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
             else os.cpu_count() or 1)
    return {
        "cpu": cpu,
        "cores": cores,
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "numpy": np.__version__,
        "platform": platform.platform(),
    }


__all__ = [
    "FILE_MODE",
    "JSON_SUFFIXES",
    "NPZ_SUFFIXES",
    "VIDEO_SUFFIXES",
    "OutputResults",
    "atomic_write",
    "check_output_dir",
    "check_output_path",
    "failure_text",
    "machine_info",
    "plot_suffixes",
    "write_json",
    "write_text",
]
