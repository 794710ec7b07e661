"""Load a script, or another test file, as a module by its path: scripts/ is not a package and
tests/ is no package either (pytest puts this folder on sys.path, so tests import this). The
loaders are signgen_bootstrap's, which the scripts and benchmarks use too."""
from __future__ import annotations

from signgen_bootstrap import load_module, load_script

__all__ = ["load_module", "load_script"]
