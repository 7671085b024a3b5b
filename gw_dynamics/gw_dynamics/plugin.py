"""gw_dynamics' registration (entry point ``gw_pointing.packages``): the truth's roles (plant,
sensors, link delay), the run's tools (recorder, player) and the truth's parameter files."""
from gw_dynamics.framework.registry import Package, Role

PACKAGE = Package(
    name='gw_dynamics',
    order=0,
    roles=(
        Role('plant', 'truth', 'gw_plant', 'gw_dynamics.ros.plant_node:PlantNode',
             'gw_dynamics.models.plant.module:PlantModule', sequence=0),
        Role('sensors', 'truth', 'gw_sensors', 'gw_dynamics.ros.sensors_node:SensorsNode',
             'gw_dynamics.models.sensors.module:SensorsModule', sequence=1),
        Role('link_delay', 'truth', 'gw_link_delay', 'gw_dynamics.ros.link_node:LinkDelayNode',
             'gw_dynamics.models.link.module:LinkModule', per_spacecraft=False, sequence=100),
        Role('recorder', 'run', 'gw_recorder', 'gw_dynamics.bag.transport.recorder_node:RecorderNode',
             per_spacecraft=False, sequence=101),
        Role('player', 'run', 'gw_player', 'gw_dynamics.bag.transport.player_node:PlayerNode',
             per_spacecraft=False, sequence=102, in_run=False),
    ),
    # sim.yaml holds the run-wide settings both worlds read
    config_files=('sim.yaml', 'orbits.yaml', 'spacecraft.yaml', 'plant.yaml', 'sensors.yaml',
                  'link.yaml'),
    jit_modules=('gw_dynamics.models.orbits.jit', 'gw_dynamics.models.link.jit'),
)
