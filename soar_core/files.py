"""Every file soar writes goes through here: a temp file in the same folder, flushed to disk, then
renamed over the target, so a reader (the progress display, `soar status`, a report made while a
sweep runs) never sees half a file and a killed writer leaves at most a `.tmp` (which
`data.results.clean_temp_files` removes). Files get the mode the user's umask gives (mkstemp's 0o600
would hide results from collaborators).
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from soar_core.lazy import torch  # loaded on first use: the report writes through here too


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _umask_mode()


@contextlib.contextmanager
def atomic_path(path: Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temp path beside `path` for a writer that wants a file name (matplotlib, ffmpeg); on
    leaving the block it is synced and renamed to `path`, or removed if the block raised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())  # the bytes are on disk before the name points at them
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """`write(f)` into a temp file beside `path`, then the rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, lambda f: f.write(text.encode()))


def atomic_write_parquet(path: Path, df: Any) -> None:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(path, lambda f: f.write(buf.getbuffer()))


def atomic_write_csv(path: Path, df: Any) -> None:
    atomic_write_text(path, df.to_csv(index=False, lineterminator="\n"))


def atomic_torch_save(obj: Any, path: Path) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, lambda f: f.write(buf.getbuffer()))
