"""Static assets that ship inside installed packages (plotly.js) are copied into static/vendor."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

from app.templating import STATIC_DIR

log = logging.getLogger(__name__)


def ensure_plotly(static_dir: Path = STATIC_DIR) -> Path | None:
    """Copy plotly.min.js from the installed ``plotly`` package (no CDN: clinics may be offline)."""
    dest = static_dir / "vendor" / "plotly.min.js"
    if dest.is_file():
        return dest
    try:
        import plotly
    except ImportError:
        log.warning("plotly is not installed; figures will not render")
        return None
    src = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not src.is_file():
        log.warning("plotly.min.js not found in the plotly package")
        return None
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_suffix(".tmp")
    shutil.copyfile(src, tmp)
    tmp.replace(dest)
    return dest
