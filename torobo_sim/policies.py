"""The meta-prior policies by name: ``torobo_sim.pvrnn.regulator`` implements them, the runner
records one in each log, and analysis groups logs by them (one list for all three)."""

POLICIES = ("adaptive", "fixed-high", "fixed-low", "graded")
STUDY_POLICIES = ("adaptive", "fixed-high", "fixed-low")  # the study's design; the rest is extra


def regime_threshold(w_high: float, w_low: float) -> float:
    """The w that separates the high-w from the low-w regime: w* = sqrt(w_H * w_L) (the
    midpoint in log w); a step is high-w where w >= w*."""
    return (float(w_high) * float(w_low)) ** 0.5
