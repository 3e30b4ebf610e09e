"""The reporting rule: an effect is named only when it is significant *and* material.

All quantities are in whitened units (the noise floor has unit variance), with ``infl`` the
variance inflation of sums under the residual's autocorrelation (``n_eff = n / infl``):

* **significant**: adding it lowers the BIC by more than ``margin`` (10 by default):
  ``ΔRSS/infl − k·log(n/infl) − 2·log(scan) ≥ margin`` (``scan``: shapes searched over);
* **held out**: in blocked cross-validation (contiguous time blocks), the RSS it removes from
  data its fit did not see, ``G_h``, satisfies ``G_h / infl ≥ margin``;
* **channel gate**: the channel's residual as a whole lies at least :data:`CHANNEL_GATE`
  (2 σ) above its noise floor; otherwise nothing is named (one candidate among dozens can
  pass the other tests by chance, most easily under heavy-tailed noise);
* **practical size**: it lowers the mean-square whitened residual by at least 1 % of the noise
  variance (a long recording makes sub-nanometre terms "significant");
* **material**: it removes a real share of the excess that is left without it,
  ``G_h / (G_h + max(0, X_left)) ≥ MIN_SHARE`` (10 %), where ``X_left = RSS_after − n`` is the
  excess over the noise that remains after every reported term.

The summary says "explained by X" only when the terms reported remove at least
:data:`EXPLAINED` (80 %) of the held-out excess; between :data:`MOSTLY` (50 %) and that it
says "mostly explained" and names the remainder; below it says the excess is unexplained and
gives its signature.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CHANNEL_GATE", "EXPLAINED", "MIN_SHARE", "MOSTLY", "explained_fraction", "material",
           "verdict"]

MIN_SHARE = 0.1
#: a channel whose whitened residual shows less excess than this (σ, autocorrelation-
#: corrected) over its noise as a whole reports no effect, however one candidate scores
CHANNEL_GATE = 2.0
EXPLAINED = 0.8
MOSTLY = 0.5


def material(gain_heldout: float, excess_left: float, infl: float, margin: float
             ) -> tuple[bool, float]:
    """Whether a term's held-out gain is significant, and its share of the excess left.

    Returns ``(significant_heldout, share)``; the caller compares ``share`` with
    :data:`MIN_SHARE`.
    """
    g = float(gain_heldout)
    share = g / (g + max(0.0, float(excess_left))) if g > 0 else 0.0
    return bool(g / max(infl, 1.0) >= margin), float(share)


def explained_fraction(heldout_before: float, heldout_after: float, n_obs: float) -> float:
    """Share of the held-out excess over the noise removed by the model, in [0, 1] (0 when
    there was no excess)."""
    xb = float(heldout_before) - float(n_obs)
    if xb <= 0:
        return 0.0
    xa = max(0.0, float(heldout_after) - float(n_obs))
    return float(np.clip(1.0 - xa / xb, 0.0, 1.0))


def verdict(frac: float, names: str, remainder: str) -> str:
    """Words for the summary: how much of the excess the named terms explain."""
    pct = f"{100 * frac:.0f} %"
    if not names:
        return f"no effect explains it; {remainder}"
    if frac >= EXPLAINED:
        tail = "" if remainder.startswith("what remains") else f"; {remainder}"
        return f"explained by {names} ({pct} of the excess on held-out data){tail}"
    if frac >= MOSTLY:
        return f"mostly explained by {names} ({pct} of the excess on held-out data); {remainder}"
    return (f"{names} explain{'s' if ',' not in names else ''} only {pct} of the excess on "
            f"held-out data; {remainder}")
