"""Watching a run while it goes: per-step observers of the closed loop.

The loop calls ``StepObservers`` once per network step with a ``StepFrame`` (the step record,
the latent states, the link poses and the joints), after it has written them to the log.
The observers are the log's own Foxglove scene (``log_scene.LogScene``: robot geometry, force
arrows, joint states, always on) and the live sinks the user asked for
(``rerun_sink.RerunSink``, ``foxglove_sink.FoxgloveSink``). See ``sink.py`` for the interface.
"""
