"""One run on disk: from a grid point to a resolved `RunConfig` (`resolve`), `--set` overrides
(`overrides`), running it with locks, signals and resume (`execute`), its provenance record, and
the planner's core-hour estimates (`costs`)."""
