"""Writing results: atomic files and the provenance line every table carries."""

from __future__ import annotations

import csv
import io
import os
import subprocess
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename,
    so an interrupted run leaves the previous file whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        # mkstemp makes the file private (0600); give it the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def unwritable(path: str | Path, folder: bool = False) -> str | None:
    """Why ``path`` (a file, or a folder with ``folder=True``) cannot be written, or None
    when it can: checked before a long job starts, so that no finished work is lost on the
    write. Folders that do not exist yet count as writable where they can be created."""
    path = Path(path)
    if not folder and path.is_dir():
        return f"{str(path)!r} is a folder, not a file"
    if folder and path.exists() and not path.is_dir():
        return f"{str(path)!r} is a file, not a folder"
    here = path if folder else path.parent
    while not here.exists():
        if here.is_symlink():  # a dangling link stands in the way of the folder
            return f"{str(here)!r} is a broken link"
        here = here.parent
    if not here.is_dir():
        return f"{str(here)!r} is a file, so no folder can be made under it"
    if not os.access(here, os.W_OK | os.X_OK):
        return f"no permission to write in {str(here)!r}"
    return None


def save_figure(fig, path: str | Path) -> None:
    """Save a matplotlib figure as PNG, atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    write_atomic(path, buf.getvalue())


def commit() -> str:
    """The short hash of the checkout's HEAD (with '+dirty' for uncommitted changes)."""
    here = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=here, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", ":/sacrifice_env", ":/baselines"],
                               capture_output=True, text=True, cwd=here, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def csv_text(rows: Iterable[Mapping], provenance: str) -> str:
    """CSV with a leading ``# provenance`` comment line."""
    rows = list(rows)
    buf = io.StringIO()
    buf.write(f"# {provenance}\n")
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [])
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def read_csv(path: str | Path) -> list[dict[str, str]]:
    """Rows of a CSV written by :func:`csv_text` (the provenance line skipped)."""
    with open(path, newline="") as f:
        lines = [line for line in f if not line.startswith("#")]
    return list(csv.DictReader(lines))
