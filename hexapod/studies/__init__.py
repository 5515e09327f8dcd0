"""Studies: the commands that run many simulations, above the simulation they drive.

cli -> studies -> simulation (:mod:`hexapod.sim`, :mod:`hexapod.runner`) -> blocks (planner,
controllers, plant, observers). Every study hands its runs to one backend
(:mod:`hexapod.studies.backend`: a process pool that survives a dead worker, or Ray):

- :mod:`~hexapod.studies.compare`: scenarios side by side (``hexapod compare``);
- :mod:`~hexapod.studies.sweep`: parameter grids, zips and random draws (``hexapod sweep``);
- :mod:`~hexapod.studies.optimize`: differential evolution over a sweep's backends
  (``hexapod optimize``);
- :mod:`~hexapod.studies.paper`: the reproduction of the paper's findings (``hexapod study``);
- :mod:`~hexapod.studies.bench`: speed, memory and convergence (``hexapod bench``).
"""
