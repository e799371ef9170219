"""The paper's claims (Sections IV-V), each with a stated criterion, checked on the study's runs."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ..metrics import RunMetrics

OFFSET_FREE_PCT = 0.5   # |offset| below this, in % of y_ref, counts as offset-free (no noise)
OFFSET_FREE_NOISY_PCT = 1.0  # ... and with 1 % measurement noise (the 5 h mean still wanders)
OFFSET_PCT = 1.0        # |offset| above this counts as a visible offset
BATCH_RANGE = (7.5, 12.5)   # "about 10 h"
REACH_RANGE = (3.5, 6.5)    # "after about 5 h"

MB = ("model-based-mu0-0.14", "model-based-mu0-0.21", "model-based-mu0-0.07")
MAIN = (*MB, "model-free", "pi")


@dataclass
class Claim:
    """One claim of the paper, checked: ``verdict`` is 'holds' or 'does not hold'."""

    claim: str
    where: str
    criterion: str
    evidence: str
    verdict: str


def _verdict(flags: list[bool]) -> str:
    """A claim holds only if it holds in every case it speaks of; the evidence says which fail."""
    return "holds" if all(flags) else "does not hold"


def check_claims(metrics: Mapping[str, Mapping[str, RunMetrics]]) -> list[Claim]:
    """Evaluate each claim on the study's metrics (scenario -> run key -> RunMetrics).

    The evidence string of each claim carries the numbers it was judged on.
    """
    m = metrics
    out = []

    # 1. model-free control is offset-free
    rows, flags = [], []
    for sc in ("light-step", "light-step-model", "daylight"):
        for key in ("model-free", "model-free-noise-free"):
            offs = [p.offset_pct for p in m[sc][key].phases]
            limit = OFFSET_FREE_PCT if "noise-free" in key else OFFSET_FREE_NOISY_PCT
            flags.append(all(abs(o) < limit for o in offs))
            rows.append(f"{sc} {'no noise' if 'noise-free' in key else '1 % noise'}: "
                        + ", ".join(f"{o:+.3f} %" for o in offs))
    out.append(Claim("The model-free controller is offset-free.", "IV.A, IV.B, V",
                     f"|mean error over the last 5 h of every phase| < {OFFSET_FREE_PCT} % of y_ref "
                     f"without noise, < {OFFSET_FREE_NOISY_PCT} % with 1 % noise",
                     "; ".join(rows), _verdict(flags)))

    # 2. model-based control shows an offset under mu0 mismatch
    rows, flags = [], []
    for sc in ("light-step", "daylight"):
        by_model = {k: [p.offset_pct for p in m[sc][k].phases] for k in MB}
        lo, hi = by_model["model-based-mu0-0.07"], by_model["model-based-mu0-0.21"]
        flags.append(all(abs(a) > OFFSET_PCT and abs(b) > OFFSET_PCT and a * b < 0 for a, b in zip(lo, hi)))
        rows.append(f"{sc}: " + "; ".join(
            f"mu0={k[-4:]}: " + ", ".join(f"{o:+.2f} %" for o in v) for k, v in by_model.items()))
    out.append(Claim("The model-based controller is sensitive to mu0: its tracking shows an offset.",
                     "IV.A, IV.B", f"|offset| > {OFFSET_PCT} % of y_ref in every phase at mu0 = 0.07 and "
                     "0.21 h^-1, with opposite signs", "; ".join(rows)
                     + " (note the offset at the nominal mu0 = 0.14 too: the simplified model is not the plant)",
                     _verdict(flags)))

    # 3. batch phase of about 10 h
    bt = {k: m["light-step"][k].batch_time for k in MAIN}
    out.append(Claim("The run starts in batch mode (D = 0) for about 10 h.", "IV.A",
                     f"initial stretch with D = 0 within {BATCH_RANGE[0]}-{BATCH_RANGE[1]} h (light-step)",
                     ", ".join(f"{k}: {v:.1f} h" for k, v in bt.items()),
                     _verdict([BATCH_RANGE[0] <= v <= BATCH_RANGE[1] for v in bt.values()])))

    # 4. the new reference is reached about 5 h after the step
    rt = {k: m["light-step"][k].phases[1].reach_time for k in MAIN}
    out.append(Claim("After the step at 30 h the new reference is reached after about 5 h.", "IV.A",
                     f"first time within 2 % of y_ref after 30 h in {REACH_RANGE[0]}-{REACH_RANGE[1]} h",
                     ", ".join(f"{k}: {v:.1f} h" if v == v else f"{k}: never" for k, v in rt.items()),
                     _verdict([REACH_RANGE[0] <= v <= REACH_RANGE[1] for v in rt.values()])))

    # 5. model-free performs better on the day/night cycle
    iae = {k: m["daylight"][k].IAE for k in (*MB, "model-free")}
    out.append(Claim("On the day/night cycle the model-free controller performs better than the "
                     "model-based one.", "IV.B, V", "IAE of model-free below the IAE of model-based "
                     "at each mu0 (1 % noise)",
                     ", ".join(f"{k}: {v * 1e3:.2f} g m^-3 h" for k, v in iae.items()),
                     _verdict([iae["model-free"] < iae[k] for k in MB])))
    return out
