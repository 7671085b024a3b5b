"""Dispersions (gw_dynamics.framework.dispersions): the truth drawn from the run seed, entry by entry,
with the declared distributions; applied by the truth modules only."""
import math

import numpy as np
import pytest

from gw_dynamics.framework import dispersions as D
from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.runner.spec import config_files, scenario_file

FILES = config_files() + [scenario_file('paper_dispersed')]


def truth(over=None, sc='a'):
    return load_node_params(FILES, f'/sc_{sc}/plant', over or {})


def table(**entries):
    return {'dispersions': {'enabled': True, **entries},
            'spacecraft': {'mass_kg': 700.0, 'inertia_diag_kgm2': [450.0, 450.0, 450.0],
                           'srp': {'reflectivity': 0.3}}}


MASS = {'param': 'spacecraft.mass_kg', 'group': 'm', 'sigma': 0.01, 'relative': True}
INERTIA = {'param': 'spacecraft.inertia_diag_kgm2', 'group': 'm', 'sigma': [1.0, 2.0, 3.0]}
REFL = {'param': 'spacecraft.srp.reflectivity', 'group': 's', 'dist': 'uniform', 'sigma': 0.05}


def test_the_paper_dispersed_table_is_complete_and_sourced():
    """What issue 12 lists: mass, inertia and its products, CoM; SRP area, reflectivity and
    centre of pressure; thruster misalignment and gain; TM stiffness; initial attitude and
    rate; sensor noise; the optional star tracker misalignment (0). Every entry says where
    its 1-sigma comes from."""
    p = truth()
    entries = {e.param: e for e in D.table(p)}
    for param in ('spacecraft.mass_kg', 'spacecraft.inertia_diag_kgm2',
                  'spacecraft.inertia_products_kgm2', 'spacecraft.com_offset_b_m',
                  'spacecraft.srp.area_m2', 'spacecraft.srp.reflectivity',
                  'spacecraft.srp.cop_offset_b_m', 'spacecraft.thrusters.misalignment_rad',
                  'spacecraft.thrusters.gain', 'spacecraft.tm.stiffness_position_s2',
                  'spacecraft.tm.stiffness_angle_s2', 'plant.initial.attitude_error_rad',
                  'plant.initial.rate_b_radps', 'sensors.star_tracker.mean_abs_error_rad',
                  'sensors.grs.position_asd_m', 'sensors.grs.angle_asd_rad',
                  'sensors.mosa_angle.asd_rad', 'sensors.star_tracker.misalignment_rad'):
        assert param in entries, param
        assert len(entries[param].source) > 10, param
    assert entries['sensors.star_tracker.misalignment_rad'].sigma == (0.0,)
    drawn = D.draw(p, 1, 0)
    assert set(drawn) == {e.name for e in D.table(p)}
    # the nominal (paper) scenario draws nothing: its truth is the nominal one
    nominal = load_node_params(config_files() + [scenario_file('paper')], '/sc_a/plant')
    assert D.draw(nominal, 1, 0) == {} and D.apply(nominal, 1, 0) == (nominal, {})


def test_draws_repeat_with_the_seed_and_differ_between_seeds_and_spacecraft():
    p = table(mass=MASS, inertia=INERTIA, refl=REFL)
    a = D.draw(p, 7, 0)
    assert a == D.draw(p, 7, 0)
    for other in (D.draw(p, 8, 0), D.draw(p, 7, 1)):
        for n in a:
            assert other[n]['value'] != a[n]['value'], n


def test_each_entry_has_its_own_stream():
    """Removing an entry, switching a group off or drawing one group alone leaves every other
    entry's value as it is (the error budget draws one group at a time)."""
    full = D.draw(table(mass=MASS, inertia=INERTIA, refl=REFL), 3, 2)
    assert D.draw(table(inertia=INERTIA, refl=REFL), 3, 2) == {n: full[n] for n in ('inertia', 'refl')}
    only_s = table(mass=MASS, inertia=INERTIA, refl=REFL)
    only_s['dispersions']['groups'] = ['s']
    assert D.draw(only_s, 3, 2) == {'refl': full['refl']}
    off = table(mass=MASS)
    off['dispersions']['enabled'] = False
    assert D.draw(off, 3, 2) == {}


def test_distributions_have_the_declared_spread():
    """Over 4000 seeds: relative normal (mass, 1 %), absolute normal per element (inertia
    1, 2, 3 kg m^2), uniform half-width 0.05 (reflectivity: std 0.05/sqrt(3)); means at the
    nominal. Tolerances ~4 standard errors."""
    p = table(mass=MASS, inertia=INERTIA, refl=REFL)
    d = [D.draw(p, s, 0) for s in range(4000)]
    m = np.array([x['mass']['value'] for x in d])
    j = np.array([x['inertia']['value'] for x in d])
    r = np.array([x['refl']['value'] for x in d])
    n = len(d)
    assert abs(m.mean() - 700.0) < 4 * 7.0 / math.sqrt(n)
    assert m.std() == pytest.approx(7.0, rel=4 / math.sqrt(2 * n))
    np.testing.assert_allclose(j.mean(0), 450.0, atol=4 * 3.0 / math.sqrt(n))
    np.testing.assert_allclose(j.std(0), [1.0, 2.0, 3.0], rtol=4 / math.sqrt(2 * n))
    assert r.min() >= 0.25 and r.max() <= 0.35
    assert r.std() == pytest.approx(0.05 / math.sqrt(3), rel=0.05)
    # elements are independent
    assert abs(np.corrcoef(j[:, 0], j[:, 1])[0, 1]) < 4 / math.sqrt(n)


def test_apply_replaces_the_values_and_leaves_the_input_alone():
    p = table(mass=MASS, inertia=INERTIA)
    before = repr(p)
    q, drawn = D.apply(p, 5, 1)
    assert repr(p) == before
    assert q['spacecraft']['mass_kg'] == drawn['mass']['value'] != 700.0
    assert q['spacecraft']['inertia_diag_kgm2'] == drawn['inertia']['value']
    assert drawn['mass']['nominal'] == 700.0 and drawn['mass']['group'] == 'm'


@pytest.mark.parametrize('entry,match', [
    ({'param': 'onboard.spacecraft.mass_kg', 'group': 'm', 'sigma': 1.0}, 'only truth parameters'),
    ({'param': 'orbit.arm_m', 'group': 'm', 'sigma': 1.0}, 'shared by the constellation'),
    ({'param': 'orbit.planets', 'group': 'm', 'sigma': 1.0}, "and the orbit's orbit.od_position_m"),
    ({'param': 'link.laser_power_w', 'group': 'm', 'sigma': 1.0}, 'shared by the constellation'),
    ({'param': 'navigaton.x', 'group': 'm', 'sigma': 1.0}, "unknown group 'navigaton'"),
    ({'param': 'spacecraft.mass_kg', 'group': 'm', 'sigma': -1.0}, 'sigma must be a number >= 0'),
    ({'param': 'spacecraft.mass_kg', 'group': 'm', 'sigma': 1.0, 'dist': 'cauchy'}, 'dist must be'),
    ({'param': 'spacecraft.inertia_diag_kgm2', 'group': 'm', 'sigma': [1.0, 2.0]}, 'has 2 elements'),
    ({'param': 'spacecraft.nothing', 'group': 'm', 'sigma': 1.0}, 'does not exist'),
    ({'param': 'spacecraft.mass_kg', 'sigma': 1.0}, 'group must name a group'),
    ({'param': 'spacecraft.mass_kg', 'group': 'm', 'sigma': 1.0, 'sigm': 2}, 'unknown keys'),
])
def test_a_malformed_table_is_a_configuration_error(entry, match):
    with pytest.raises(ConfigError, match=match):
        D.draw(table(bad=entry), 1, 0)


def test_unknown_group_selection_is_refused():
    p = table(mass=MASS)
    p['dispersions']['groups'] = ['masses']
    with pytest.raises(ConfigError, match="unknown groups \\['masses'\\]"):
        D.draw(p, 1, 0)


def test_the_truth_modules_are_built_from_their_draws_and_the_flight_software_is_not():
    """Kernel of paper_dispersed: each plant's constants and each sensor's noise are the drawn
    ones; navigation and DFACS keep the nominal on-board values; the kernel reports the
    draws of both truth modules; the launcher's report (dispersions.report) is the same."""
    from gw_dynamics.runner.kernel import Kernel
    k = Kernel(FILES, {'sim.duration_s': 1.0, 'sim.seed': 11, 'run.dir': '', 'run.record': False})
    rep = k.dispersions()
    assert rep == D.report(FILES, {'sim.duration_s': 1.0, 'sim.seed': 11}, ['a', 'b', 'c'], 11)
    masses = set()
    for sc, name in enumerate('abc'):
        m = k.mods[sc]
        d = rep[name]
        assert m['plant'].pp.m_platform_kg == d['mass']['value']
        np.testing.assert_allclose(np.diag(m['plant'].pp.j_platform_b), d['inertia']['value'])
        assert m['plant'].pp.j_platform_b[0, 1] == d['inertia_products']['value'][0]
        np.testing.assert_allclose(m['plant'].pp.thr_gain, d['thruster_gain']['value'])
        assert m['sensors'].st.p.mean_abs_error_rad == d['star_tracker_noise']['value']
        np.testing.assert_allclose(m['sensors'].grs.p.ang_asd_rad, d['grs_angle_noise']['value'])
        # the star tracker still reports its datasheet accuracy
        assert m['sensors'].st_sigma_datasheet == pytest.approx(5e-6 * math.sqrt(math.pi / 2))
        masses.add(m['plant'].pp.m_platform_kg)
        nav, dfacs = m['navigation'], m['dfacs']
        assert 'dispersions' not in nav.params and 'spacecraft' not in nav.params
        assert nav.est.f.model.pp.m_platform_kg == 700.0
        assert nav.est.f.cfg.sigma_st_rad == pytest.approx(5e-6 * math.sqrt(math.pi / 2))
        np.testing.assert_allclose(dfacs.loops.inertia, 450.0)
    assert len(masses) == 3


ACQ = config_files() + [scenario_file('acquisition')]


def test_the_orbit_determination_error_is_the_truths_orbit_the_same_in_every_module():
    """orbit.od_* (acquisition): each spacecraft's initial-state offset drawn on its own
    stream; every module that propagates the truth orbit (the plants, the link delay) builds
    the same ephemeris from all three draws; the ground's ephemeris (navigation's) is the
    design; the drawn offsets are in the report; a plant's own parameters keep the nominal
    offsets (the ephemeris applies the draws, never twice)."""
    from gw_dynamics.models.orbits.core import OrbitConfig, initial_state, kepler_state, design_elements
    over = {'sim.seed': 3}
    cfgs = {fqn: OrbitConfig.from_params(load_node_params(ACQ, fqn, over))
            for fqn in ('/sc_a/plant', '/sc_b/plant', '/sc_c/plant', '/link_delay')}
    assert len(set(cfgs.values())) == 1
    cfg = cfgs['/link_delay']
    rep = D.report(ACQ, over, ['a', 'b', 'c'], 3)
    want_r = [x for sc in 'abc' for x in rep[sc]['od_position']['value']]
    want_v = [x for sc in 'abc' for x in rep[sc]['od_velocity']['value']]
    assert list(cfg.offset_r_m) == want_r and list(cfg.offset_v_mps) == want_v
    assert rep['a']['od_position']['group'] == 'orbit_determination'
    # the kernel reports the same draws (the plant's own spacecraft's offsets among them)
    from gw_dynamics.runner.kernel import Kernel
    k = Kernel(ACQ, {**over, 'sim.duration_s': 1.0, 'run.dir': '', 'run.record': False})
    assert k.dispersions() == rep
    with pytest.raises(ConfigError, match='its sigma is absolute'):
        D.draw({'dispersions': {'enabled': True, 'od': {
            'param': 'orbit.od_position_m', 'group': 'o', 'sigma': 1.0, 'relative': True}}}, 1, 0)
    assert 1e2 < np.abs(want_r).max() < 2e4 and np.abs(want_v).max() < 1e-2    # 3.4 km, 1 mm/s
    r, v = initial_state(cfg)
    r0, v0 = kepler_state(design_elements(cfg), 0.0)
    np.testing.assert_array_equal(r, r0 + np.reshape(want_r, (3, 3)))
    np.testing.assert_array_equal(v, v0 + np.reshape(want_v, (3, 3)))
    # another seed, other offsets; the ground's ephemeris has none
    assert OrbitConfig.from_params(load_node_params(ACQ, '/link_delay', {'sim.seed': 4})) != cfg
    nav = load_node_params(ACQ, '/sc_a/navigation', over)
    assert OrbitConfig.from_params(nav, 'onboard.orbit').offset_r_m == ()
    assert 'orbit' not in nav and 'dispersions' not in nav
    # the plant's own parameters: nominal offsets, the draws of its other entries (none here)
    q, drawn = D.apply(load_node_params(ACQ, '/sc_a/plant', over), 3, 0)
    assert drawn == {} and q['orbit']['od_position_m'] == [0.0, 0.0, 0.0]


def test_a_nominal_orbit_keeps_its_configuration_and_its_cache_key():
    """No offsets drawn (every scenario but acquisition): the configuration is the one it
    always was (cache key, and so every nominal run's bytes)."""
    from gw_dynamics.models.orbits.core import OrbitConfig, cache_key
    cfg = OrbitConfig.from_params(truth())
    assert cfg.offset_r_m == () and cfg.offset_v_mps == ()
    assert 'offset_r_m' not in cfg.to_dict() and 'offset_v_mps' not in cfg.to_dict()
    same = OrbitConfig(**{**cfg.to_dict(), 'offset_r_m': [0.0] * 9})
    assert same == cfg and cache_key(same, 0, 1) == cache_key(cfg, 0, 1)
    with pytest.raises(ConfigError, match='offset_r_m .* must be 9 finite numbers'):
        OrbitConfig(**{**cfg.to_dict(), 'offset_r_m': [1.0] * 8})
    with pytest.raises(ConfigError, match=r'orbit.od_position_m must be finite'):
        D.orbit_offsets({'orbit': {'od_position_m': [1.0, float('nan'), 0.0]}})
    with pytest.raises(ConfigError, match=r'orbit.od_velocity_mps must have 3 elements'):
        D.orbit_offsets({'orbit': {'od_velocity_mps': [1.0, 0.0]}})
