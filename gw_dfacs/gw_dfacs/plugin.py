"""gw_dfacs' registration (entry point ``gw_pointing.packages``): the DFACS role, its
parameter files (the controller synthesised by gw_dfacs.design) and its compiled kernels."""
from gw_dynamics.framework.registry import Package, Role

PACKAGE = Package(
    name='gw_dfacs',
    order=20,
    roles=(Role('dfacs', 'flight', 'gw_dfacs', 'gw_dfacs.dfacs_node:DfacsNode',
                'gw_dfacs.dfacs_module:DfacsModule', sequence=3),),
    config_files=('dfacs.yaml', 'controller.yaml'),
    jit_modules=('gw_dfacs.hinf_jit',),
)
