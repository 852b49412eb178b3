"""Where installed data lives: this package's config/, and the interface packages' share."""

from pathlib import Path
import sys

PACKAGE = 'formation_ros'


def package_share(package: str) -> Path | None:
    """share/<package> of the ament index, else of this prefix (pip); None if not installed."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except (ImportError, LookupError, OSError):
        pass
    installed = Path(sys.prefix) / 'share' / package
    return installed if installed.is_dir() else None


def share_directory() -> Path:
    """Return share/formation_ros: of the ament index, of this prefix (pip), or the source tree."""
    installed = package_share(PACKAGE)
    if installed is not None and (installed / 'config').is_dir():
        return installed
    return Path(__file__).resolve().parent.parent


def config_file(name: str) -> Path:
    """A scenario file shipped in config/."""
    return share_directory() / 'config' / name
