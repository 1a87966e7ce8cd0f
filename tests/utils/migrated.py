"""A migrated SQLite database, copied from one template per test process instead of migrating each time.

The template is migrated (Alembic upgrade head, as `t3 migrate` does) the first time a test asks for one;
every later request copies the file. Tests of the migrations themselves migrate for real.
"""

import atexit
import shutil
import tempfile
from pathlib import Path

from app.storage.migrate import upgrade

_template: list[Path] = []


def migrated_sqlite_copy(path: Path) -> str:
    """A database at the newest schema at `path` (a new file); its SQLAlchemy URL."""
    if not _template:
        folder = Path(tempfile.mkdtemp(prefix="t3-migrated-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        template = folder / "t3.sqlite"
        upgrade(f"sqlite:///{template}")
        _template.append(template)
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(_template[0], path)
    return f"sqlite:///{path}"
