"""Memory of reading a big long CSV whole (issue 22: a 54 MB file in <= 300 MB peak).

The peak resident set of a fresh interpreter (imports included) is measured with
getrusage in a subprocess, so that nothing this test process allocated counts.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

_CHILD = r"""
import json, resource, sys
from enclosed_mass.io import read_pressure
d = read_pressure(sys.argv[1])
print(json.dumps({"shape": list(d.pressure.shape), "peak_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


@pytest.mark.slow
def test_54_mb_long_csv_is_read_in_at_most_300_mb(tmp_path):
    ang = np.round(np.arange(-360.0, 360.0, 0.2), 1)
    n_cycles = 830
    f = tmp_path / "big.csv"
    rng = np.random.default_rng(0)
    with open(f, "w") as out:
        out.write("cycle,crank_angle_deg,pressure_bar\n")
        for k in range(n_cycles):
            p = 1.0 + 40.0 * np.exp(-((ang / 40.0) ** 2)) + 0.01 * rng.standard_normal(ang.size)
            out.write("".join(f"{k + 1},{a:.1f},{x:.5f}\n" for a, x in zip(ang.tolist(), p.tolist())))
    assert f.stat().st_size > 54e6
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}  # this checkout, nothing inherited
    run = subprocess.run([sys.executable, "-c", _CHILD, str(f)], capture_output=True, text=True,
                         env=env, timeout=600)
    assert run.returncode == 0, run.stderr
    res = json.loads(run.stdout.strip().splitlines()[-1])
    assert res["shape"] == [n_cycles, ang.size]
    assert res["peak_bytes"] <= 300e6, f"peak RSS {res['peak_bytes'] / 1e6:.0f} MB"
