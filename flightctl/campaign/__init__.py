"""Monte Carlo campaigns over the parameter grid of Sect. IV-D (Tables V and VI).

    grid        the grid over P (11) and the ellipsoid E_p (12)
    tasks       one run as a self-contained task (pool process or Dask worker)
    execution   planning, the local pool / Dask backends, progress, resume
    store       DIR/campaign.json, DIR/runs.csv, DIR/series/*.npz
    metrics     the statistics of Tables V and VI and of Fig. 6
    tables      DIR/summary.md and DIR/summary.csv
    plots       Figs. 4-6 and the aperture success rates
    command     `flightctl campaign`
"""
