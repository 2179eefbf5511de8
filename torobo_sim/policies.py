"""The meta-prior policies by name: ``torobo_sim.pvrnn.regulator`` implements them, the runner
records one in each log, and analysis groups logs by them (one list for all three)."""

POLICIES = ("adaptive", "fixed-high", "fixed-low", "graded")
STUDY_POLICIES = ("adaptive", "fixed-high", "fixed-low")  # the study's design; the rest is extra
