"""Output folders: made once, checked writable, with one error naming the folder."""

from __future__ import annotations

from pathlib import Path

from teleop_drake.common.errors import UserError


def prepare_output_dir(path: Path | str, field: str = "output folder") -> Path:
    """Creates the folder (and its parents) and checks that it can be written; UserError naming
    ``field`` and the folder otherwise."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise UserError(f"{field} cannot be written: {path} ({e.strerror or e})") from None
    return path
