"""Why model-form error must not steer the description (issue 19): the joint posterior's step per plant class.

    python benchmarks/joint_step_diagnosis.py                       # this release
    PYTHONPATH=<worktree of b1d6816>/src python benchmarks/joint_step_diagnosis.py   # the release before

For every item of the independent plant's classes (``studies.plant_classes``, the bench's items
and priors), the default ``mle`` once; printed per class: the median data weight over the white
noise (``sigma_weight / sigma_white``, the misfit the rule ``joint_misfit_limit`` reads), the
share of cycles whose reported estimate took the joint step, the mean step of each declared
quantity [its sigmas] and the mean mass shift of the step [%], the mean move of the fitted IVC
temperature from its prior [K], and the reported estimate's mean error [%] and RMS z. On the
release before, the step moved the compression ratio by -1 to -1.6 sigmas on every class with
model error and the mass by +2 to +5 %; on this one those cycles hold the temperature at its
prior and take no step.

Evidence class: independent plant.
"""

from __future__ import annotations

import math
import time

import numpy as np

from enclosed_mass.studies import plant_classes as pc

QUANTITIES = ("compression_ratio", "tdc_phase", "cv_level", "wall_temperature")


def class_rows(key: str) -> list:
    """Per item of class ``key``: (truth [kg], CycleEstimate, IVC-temperature prior [K])."""
    d = pc.build_class(key, pc.CLASSES[key][1]["full"])
    return [(float(d.truths[j]), c, float(d.priors[j])) for j, (c, _) in enumerate(pc.estimate_items(d, "mle"))
            if c is not None and c.ok]


def summary(rows) -> dict:
    def g(c, k):
        v = c.diagnostics.get(k, math.nan)
        return float(v) if v is not None else math.nan

    t = np.array([r[0] for r in rows])
    m = np.array([r[1].mass for r in rows])
    se = np.array([r[1].standard_error for r in rows])
    joint = np.array([g(c, "joint") == 1.0 for _, c, _ in rows])
    shift = np.array([g(c, "joint_mass_shift") for _, c, _ in rows]) / t
    return dict(
        n=len(rows),
        ratio=float(np.nanmedian([g(c, "sigma_weight") / g(c, "sigma_white") for _, c, _ in rows])),
        joint=float(joint.mean()),
        steps={q: float(np.nanmean([g(c, f"joint_{q}") if g(c, "joint") == 1.0 else 0.0 for _, c, _ in rows]))
               for q in QUANTITIES},
        shift=float(np.nanmean(np.where(joint, shift, 0.0))) * 100,
        t_move=float(np.nanmean([g(c, "temperature_ivc") - p for _, c, p in rows])),
        err=float(np.mean(m / t - 1)) * 100,
        rms_z=float(np.sqrt(np.mean(((m - t) / se) ** 2))),
    )


def main():
    t0 = time.perf_counter()
    print("| class | cycles | misfit ratio (median) | joint share | mean step [sigmas]: "
          + ", ".join(QUANTITIES) + " | mass shift of the step % | fitted T - prior K | mean error % | RMS z |")
    print("|---|---|---|---|---|---|---|---|---|")
    for key in pc.CLASSES:
        s = summary(class_rows(key))
        steps = " / ".join(f"{s['steps'][q]:+.2f}" for q in QUANTITIES)
        print(f"| {key} | {s['n']} | {s['ratio']:.1f} | {s['joint']:.2f} | {steps} | {s['shift']:+.2f} | "
              f"{s['t_move']:+.1f} | {s['err']:+.2f} | {s['rms_z']:.2f} |", flush=True)
    print(f"wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
