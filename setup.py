"""Build step that ships numba's cache of the default path (issue 21: a fast first run).

``build_py`` copies the package as usual, then runs
:func:`enclosed_mass.studies.demo.warm_up` on the copy, so that the wheel carries the
compiled kernels in the package's ``__pycache__`` folders. numba keys its cache on the
source's content hash, the bytecode, its version and the CPU: on the machine that builds
(``pip install .`` builds where it installs) the first run loads instead of compiling;
anywhere else numba compiles as usual. The step is best effort: if it fails, the build
goes on without the cache. ``ENCLOSED_MASS_NO_PRECOMPILE=1`` skips it.
"""

import os
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildWithKernelCache(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False) or os.environ.get("ENCLOSED_MASS_NO_PRECOMPILE"):
            return
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        # pip's isolated build environment reaches its packages through PYTHONPATH: keep it
        env["PYTHONPATH"] = os.pathsep.join([os.path.abspath(self.build_lib)] + [p for p in sys.path if p])
        print("enclosed-mass: compiling numerical kernels into the package's cache (about a minute)")
        try:
            subprocess.run([sys.executable, "-c", "from enclosed_mass.studies.demo import warm_up; warm_up()"],
                           env=env, check=True, timeout=1800)
        except (OSError, subprocess.SubprocessError) as exc:
            print(f"enclosed-mass: warning: kernels not precompiled ({exc}); the first run compiles them")


setup(cmdclass={"build_py": BuildWithKernelCache})
