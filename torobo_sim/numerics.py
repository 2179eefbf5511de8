"""The numerics version: one integer naming what the closed loop computes, step by step.

Bump ``NUMERICS_VERSION`` whenever a run with the same task file, model, policy and seed
would log different step records: a changed equation, constant, integrator, solver option,
float precision, the order of floating-point operations, a random stream's use, or a
dependency update that changes the numbers. The golden test (``tests/test_golden.py``,
``tests/golden/numerics.json``) fails until the version here and the golden fingerprint are
updated together (``python -m torobo_sim.runner.golden --write``); every log records the
version in its ``provenance`` record, every study block records it in its header, and a
block made with another version is listed as stale by ``torobo-sim docs --check``.

Do not bump it for changes that leave the step records as they were (logging, analysis,
docs, speed-ups that are bit-identical).
"""

NUMERICS_VERSION = 1
