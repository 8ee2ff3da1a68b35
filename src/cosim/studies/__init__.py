"""Studies: parameter sweeps and Monte Carlo of the scenarios, run on Dask."""
