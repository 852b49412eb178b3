"""Where the package's installed data (config/) lives: colcon install, venv or source tree."""

from pathlib import Path
import sys

PACKAGE = 'formation_ros'


def share_directory() -> Path:
    """Return share/formation_ros: of the ament index, of this prefix (pip), or the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, OSError):
        pass
    installed = Path(sys.prefix) / 'share' / PACKAGE
    if (installed / 'config').is_dir():
        return installed
    return Path(__file__).resolve().parent.parent


def config_file(name: str) -> Path:
    """A scenario file shipped in config/."""
    return share_directory() / 'config' / name
