"""Rerun recordings of episodes and training runs, and static PNG figures of episodes.

Nothing here runs its own episode loop: recording hooks into
:func:`uwloc.planners.episode.run_episode`, so a recorded episode is the same episode unrecorded.
Submodules import rerun or matplotlib; import them directly:

- :mod:`uwloc.record.episode`: ``record_episode(env, planner, seed, path)``, one ``.rrd`` each
- :mod:`uwloc.record.training`: ``TrainingRecorder(path)`` for the trainer
- :mod:`uwloc.record.figures`: ``plot_episode(env, planner, seed, path)``, a top-down PNG

See ``docs/recording.md`` for what is logged where.
"""
