"""flowahead.evaluation: the one pipeline and everything it measures and draws.

- settings.py: typed, frozen RunSettings (source, lengths, grid, forecaster, anticipators)
- pipeline.py: ``run(settings, out) -> RunResult``, the function every caller uses
- data.py, stages.py: the cached stages (data, align, learn, sweep, baselines)
- protocols.py: the engine every model runs through (tick by tick or in batch)
- results.py: RunResult (versioned, JSON round trip, ``metrics()`` = metrics.json)
- prediction_metrics.py, collision_metrics.py: the measures
- figure_data.py, figures.py, report.py: what is shown, how it is drawn, the report
- example_data.py: a small known-answer Recording for examples and tests

See docs/architecture.md.
"""
