"""The rules of the verdicts, in one place: the thresholds as named constants and the small
functions that turn a number (with its error) into a verdict.

Every claim row writes its "threshold" text from these same constants, so the rule printed next
to a verdict is the rule that made it. Verdicts: holds, partly, does not hold, not measured.

Why these values:

* bands on a deviation ``(holds, partly)``: the paper's own words set the scale ("very close",
  "about 20%", "about constant", "a factor of about 7"); "holds" is within the precision the
  words suggest, "partly" within twice that, beyond it "does not hold";
* a change or a difference counts only when it exceeds ``SIGNIFICANT`` errors (the paired
  standard error over members, or a single run's own error): 3 errors make a chance result
  unlikely for the 4 packings of the study even with Student's t (p ~ 0.06 two-sided at 3 dof);
* a claim that is a conjunction (E *and* G constant; both branches) takes the weakest verdict of
  its parts (``weakest``): a -40% change of G is "does not hold" whatever E does.
"""

from __future__ import annotations

import math

HOLDS, PARTLY, FAILS, NOT_MEASURED = "holds", "partly", "does not hold", "not measured"
VERDICTS = (HOLDS, PARTLY, FAILS, NOT_MEASURED)

SIGNIFICANT = 3.0  # a change or difference counts when it exceeds this many errors

# claim 1: |G/E - (1 + kt/kn)/2|; "remarkably ... very close to the prediction"
GE_TOL = (0.03, 0.075)
# claim 2a/2b: |M2/M1 - 0.8|; "about 20% smaller"
SOFTENING_PAPER = 0.8
SOFTENING_TOL = (0.1, 0.2)
# claim 2c: the least drop of M2/M1 from -eps_v = 0.04 to 0.005 that counts as softer
SOFTER_MIN = 0.02
# claim 2d: relative deviation of 2 pi M1/(kn z phi) from the theory's 1 (E), (1 + kt/kn)/2 (G)
FABRIC_TOL = (0.05, 0.10)
# claim 3: |relative change| over the range (per member, linear fit): "about constant"
CONSTANT_TOL = (0.10, 0.20)
# claim 5: -tau has saturated when the slope over the plateau window is below this fraction of
# the initial slope (a 0.3-wide window then rises by < 3% of a plateau reached at x_c ~ 1)
SATURATED = 0.1
# claim 5c: |beta - 1.7| of the plateau exponent tau_p ~ |eps_v|^beta; with two branches a
# factor 2.25 apart in |eps_v|, 0.2 in beta is a 15% error of the plateau ratio
BETA_PAPER = 1.7
BETA_TOL = (0.2, 0.5)
# claim 5d: relative rms distance D of the two scaled curves (0: perfect collapse; 0.1 is about
# the packings' spread of the -0.04 plateau, std/mean = 11% in the earlier N = 3000 ensemble)
COLLAPSE_TOL = (0.10, 0.20)
# claim 6a: theory/fit of the -A/E slope within a factor of the paper's 7; linear means R^2 >=
SLOPE_THEORY = 0.5
SLOPE_FACTOR_PAPER = 7.0
SLOPE_FACTOR_TOL = (1.5, 3.0)
LINEAR_R2 = 0.9
# claims 6b, 6c: two methods "agree within the error bars": |difference| <= AGREE errors;
# they differ when it exceeds SIGNIFICANT errors; in between: partly
AGREE = 2.0
# claim 8: a quantity depends on mu when its paired change from mu = 1 is significant and its
# relative size exceeds these bands
FRICTION_TOL = (0.10, 0.20)
FRICTION_MIN = 0.5  # the paper: "larger than 0.5"
# the full tensor along a simple shear (figures_full.py): an identity the code states exactly
# (method 1's no-torque identity, the general form against the fabric sum, C1211 = C2111 of a
# frictionless relaxed response) holds "to round-off" when its largest residual is at most
# ROUND_OFF of the tensor's scale max |C1111| (sums of O(1000) terms: ~1e-13 relative; a
# relaxation to ftol 1e-8 leaves ~1e-10)
ROUND_OFF = 1e-9


def verdict_tol(deviation: float, tol: tuple[float, float]) -> str:
    """holds if ``deviation <= tol[0]``, partly if ``<= tol[1]``, else does not hold."""
    if deviation is None or not math.isfinite(deviation):
        return NOT_MEASURED
    return HOLDS if deviation <= tol[0] else PARTLY if deviation <= tol[1] else FAILS


def weakest(verdicts) -> str:
    """The verdict of a conjunction: does not hold if any measured part fails, partly if any is
    partial, holds if all hold (not measured if no part was)."""
    v = [x for x in verdicts if x != NOT_MEASURED]
    if not v:
        return NOT_MEASURED
    return FAILS if FAILS in v else PARTLY if PARTLY in v else HOLDS


def mixed(verdicts) -> str:
    """The verdict of a claim over several paths judged each on its own: holds if all hold,
    does not hold if all fail, else partly."""
    v = [x for x in verdicts if x != NOT_MEASURED]
    if not v:
        return NOT_MEASURED
    if all(x == HOLDS for x in v):
        return HOLDS
    if all(x == FAILS for x in v):
        return FAILS
    return PARTLY


def known(err: float | None) -> float:
    """An error for comparisons: unknown (NaN, None) counts as 0."""
    return err if err is not None and math.isfinite(err) else 0.0


def significant_sign(value: float, err: float, sign: float) -> str:
    """holds if ``sign * value`` exceeds SIGNIFICANT errors, partly if of the right sign only,
    else does not hold (an unknown error counts as 0)."""
    if not math.isfinite(value):
        return NOT_MEASURED
    return (HOLDS if sign * value > SIGNIFICANT * known(err) else
            PARTLY if sign * value > 0 else FAILS)


def agreement(diff: float, err: float) -> str:
    """Two measurements agree (holds) when ``|diff| <= AGREE err``, differ (does not hold) when
    ``|diff| > SIGNIFICANT err``, partly in between; not measured without a finite error."""
    if not (math.isfinite(diff) and err is not None and math.isfinite(err) and err > 0):
        return NOT_MEASURED
    return HOLDS if abs(diff) <= AGREE * err else FAILS if abs(diff) > SIGNIFICANT * err \
        else PARTLY


def band_text(name: str, tol: tuple[float, float], pct: bool = False) -> str:
    """``"<name> <= a: holds, <= b: partly"`` written from the bands."""
    a, b = (f"{t:.0%}" if pct else f"{t:g}" for t in tol)
    return f"{name} <= {a}: holds, <= {b}: partly, else does not hold"


AGREE_TEXT = (f"|difference| <= {AGREE:g} errors: holds (agree), > {SIGNIFICANT:g} errors: does "
              "not hold, between: partly")
