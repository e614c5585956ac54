"""Memory of reading a big long CSV whole (issue 22: a 54 MB file in <= 300 MB peak).

The peak resident set of a fresh interpreter (imports included) is measured in a
subprocess as its VmHWM (Linux): the high-water mark of its own memory map. getrusage's
maxrss would not do: after fork/vfork and exec it keeps the parent's (this test
process's) peak.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

_CHILD = r"""
import json, sys
from enclosed_mass.io import read_pressure
d = read_pressure(sys.argv[1])
with open("/proc/self/status") as f:
    hwm = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
print(json.dumps({"shape": list(d.pressure.shape), "peak_bytes": hwm * 1024}))
"""


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="VmHWM is Linux only")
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
    # a first run on a small file fills the compiled-code cache: the peak measured below is
    # that of reading, not of compiling the parser
    small = tmp_path / "small.csv"
    small.write_text("cycle,crank_angle_deg,pressure_bar\n" + "".join(
        f"1,{a:.1f},{1.0 + 40.0 * np.exp(-((a / 40.0) ** 2)):.5f}\n" for a in ang))
    subprocess.run([sys.executable, "-c", _CHILD, str(small)], env=env, timeout=600,
                   capture_output=True, check=True)
    run = subprocess.run([sys.executable, "-c", _CHILD, str(f)], capture_output=True, text=True,
                         env=env, timeout=600)
    assert run.returncode == 0, run.stderr
    res = json.loads(run.stdout.strip().splitlines()[-1])
    assert res["shape"] == [n_cycles, ang.size]
    assert res["peak_bytes"] <= 300e6, f"peak RSS {res['peak_bytes'] / 1e6:.0f} MB"
