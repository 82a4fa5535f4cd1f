"""Progress bars: tqdm, left to decide where to draw.

``disable=None`` makes tqdm draw only on a terminal, so piped or logged output gets no
carriage-return redraws; where ``TQDM_DISABLE`` is set no ``disable`` is passed at all, since an
explicit argument would override that environment default of tqdm's. ``--no-progress``
(``enabled=False``) turns a bar off everywhere.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = ["progress_bar"]


def progress_bar(total: int, enabled: bool = True, **kwargs: Any) -> Any:
    """A tqdm bar of ``total`` (``kwargs`` go to tqdm): off when not ``enabled``, else drawn
    where tqdm decides (a terminal, and not under ``TQDM_DISABLE``)."""
    from tqdm import tqdm

    if not enabled:
        choice: dict[str, Any] = {"disable": True}
    else:
        choice = {} if "TQDM_DISABLE" in os.environ else {"disable": None}
    return tqdm(total=total, dynamic_ncols=True, **choice, **kwargs)
