"""The one progress bar of p3's long work (demonstrations, training, evaluation, sweeps): tqdm on
stderr, with the same settings everywhere."""

from __future__ import annotations

import sys

__all__ = ["bar"]


def bar(total: int, desc: str, unit: str, enabled: bool = True, initial: int = 0):
    """A tqdm bar (a no-op where not `enabled`); update it with `.update(n)`, add numbers with
    `.set_postfix_str(...)`, end it with `.close()` or a `with` block."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=not enabled, file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
