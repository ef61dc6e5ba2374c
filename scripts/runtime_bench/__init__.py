"""The networked runtime benchmark behind ``scripts/bench_runtime.py`` and docs/runtime.md.

* :mod:`runtime_bench.sampler`: what is read of a running launch (``/proc``, ``ss``, the
  liveliness tokens, the launch's JSON lines);
* :mod:`runtime_bench.runner`: one run per N, started, sampled and stopped; the geometry
  sweep; the facts of the code and the machine;
* :mod:`runtime_bench.analysis`: from samples to figures, and the verdicts;
* :mod:`runtime_bench.report` with ``template.md``: the document, prose in the template
  and tables from the figures.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "runtime.md"
PERIOD = 0.05  # [s] one tick at 20 Hz
