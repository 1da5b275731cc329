"""Studies that compose the synthetic scenes with the geometry core.

* :mod:`.table3`: the triangulation accuracy suite, the paper's Table III on synthetic scenes
  with exact ground truth (``run_table3(Table3Config) -> Table3Report``).
* :mod:`.avoid`: a simulated Table IV, online collision avoidance around triangulated
  glassware (``run_avoid(AvoidConfig) -> AvoidReport``).
* :mod:`.plots`: the PNG plots of both.

The package imports nothing itself; import each study from its module.
"""
