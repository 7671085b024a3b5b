"""gw_navigation: navigation and guidance of one spacecraft.

Flight numeric cores (no middleware): ``estimators`` (the baselines), ``mekf`` (the MEKF of
eqs 19-43), ``guidance`` (desired attitude, pointing error), ``paa`` (point-ahead angles),
``acquisition`` (section 3.1). Module: ``navigation_module``; ROS 2 adapter:
``navigation_node``. Mission evaluation, never on board: ``evaluation`` (metrics, report,
Monte Carlo, error budget, one-year PAA).
"""
