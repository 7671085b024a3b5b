"""gw_navigation's registration (entry point ``gw_pointing.packages``): the navigation role,
its on-board parameter files, its compiled filters, and the evaluation the runner calls at
the end of a run (metrics from the bag, the report)."""
from gw_dynamics.framework.registry import Package, Role

PACKAGE = Package(
    name='gw_navigation',
    order=10,
    roles=(Role('navigation', 'flight', 'gw_navigation',
                'gw_navigation.navigation_node:NavigationNode',
                'gw_navigation.navigation_module:NavigationModule', sequence=2),),
    config_files=('onboard.yaml', 'navigation.yaml'),
    jit_modules=('gw_navigation.mekf_jit', 'gw_navigation.stkf_jit'),
    hooks={'metrics': 'gw_navigation.evaluation.analysis:run_metrics',
           'report': 'gw_navigation.evaluation.report:make_report',
           'key_results': 'gw_navigation.evaluation.report:key_results'},
)
