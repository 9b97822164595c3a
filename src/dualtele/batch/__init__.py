"""The batched lock-step runner: many runs of the three nodes stepped by one compiled loop
(kernel.py) over the same tick kernels as the single-run runner, for sweeps. pack.py says what
it covers and lays the runs out; runner.py runs them and gives each run's result."""
