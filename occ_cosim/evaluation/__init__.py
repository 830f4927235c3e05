"""Running episodes for results: single runs and run directories, batches and their executors and
tables, reports, learning the observation model, the benchmark."""
