# Physical parameters of the spacecraft as they truly are (the truth: plant, sensors). The
# flight software has its own nominal copy (gw_navigation/config/onboard.yaml) and never reads
# this file; dispersions (gw_dynamics.framework.dispersions, scenario paper_dispersed) draw these values
# around the nominal ones. Sources: the reference paper's Table 1 unless noted;
# what the paper leaves out comes from public LISA / LISA Pathfinder (LPF) values or is an
# engineering assumption, said so on each line.
/**:
  ros__parameters:
    spacecraft:
      mass_kg: 700.0                               # platform (with MOSA1), Table 1
      inertia_diag_kgm2: [450.0, 450.0, 450.0]     # platform about its CoM, frame b, Table 1
      inertia_products_kgm2: [0.0, 0.0, 0.0]       # J_xy, J_xz, J_yz (principal axes along b by design)
      com_offset_b_m: [0.0, 0.0, 0.0]              # true platform CoM from the design's (every
                                                   # position below is from the design's CoM)
      mosa2:
        mass_kg: 20.0                              # assumed: telescope + optical bench + GRS of one MOSA
        inertia_diag_kgm2: [0.3, 0.8, 0.8]         # about its CoM, frame T2 (elongated along the optical axis); assumed
        pivot_b_m: [0.0433, -0.025, 0.0]           # pivot 5 cm from the SC centre along T2's nominal axis; assumed
        com_from_pivot_t2_m: [0.3, 0.0, 0.0]       # MOSA2 CoM 0.3 m forward of the pivot (its rotation moves the system CoM)
        torque_max_nm: 1.0e-3                      # drive torque authority; assumed (piezo drive with gear)
        torque_noise_asd_nm: 1.0e-9                # drive torque noise [N m/rtHz]; assumed
      tm:
        mass_kg: 1.96                              # Table 1 (LISA/LPF Au-Pt cube)
        inertia_kgm2: 6.9e-4                       # Table 1 (isotropic cube)
        stiffness_position_s2: [-1.0e-6, -1.0e-6, -1.0e-6]   # TM-SC coupling omega^2 (F = -m k r); LPF measured
                                                   # about -1.3e-6 s^-2 (Armano et al. 2016, PRL 116, 231101): negative = unstable
        stiffness_angle_s2: [-1.0e-6, -1.0e-6, -1.0e-6]      # rotational counterpart (T = -J k phi); LPF order of magnitude
      grs:
        housing1_t1_m: [0.35, 0.0, 0.0]            # TM1 housing centre along MOSA1's axis from the SC centre; assumed
        housing2_from_pivot_t2_m: [0.30, 0.0, 0.0] # TM2 housing centre along MOSA2's axis from its pivot; assumed
        force_noise_asd_n: 1.0e-14                 # GRS actuation force noise, Table 1
        torque_noise_asd_nm: 2.3e-16               # actuation torque noise: Table 1's force noise x 23 mm, half
                                                   # the 46 mm side of the LISA / LPF test mass (lever arm assumed)
        force_max_n: 1.0e-6                        # actuation authority (wide-range mode); assumed
        torque_max_nm: 1.0e-9                      # assumed
      thrusters:
        # 12 micro-thrusters in 4 clusters of 3 on the side wall (radius 1 m, azimuth 45/135/225/315 deg,
        # z = +-0.3 m). Force directions on the SC (unit). Equal thrust on all 12 gives zero net force and
        # torque, so every wrench is produced around a common bias (allocation in gw_dfacs). Assumed layout.
        positions_b_m: [0.7071, 0.7071, 0.3, 0.7071, 0.7071, 0.3, 0.7071, 0.7071, 0.3,
                        -0.7071, 0.7071, -0.3, -0.7071, 0.7071, -0.3, -0.7071, 0.7071, -0.3,
                        -0.7071, -0.7071, 0.3, -0.7071, -0.7071, 0.3, -0.7071, -0.7071, 0.3,
                        0.7071, -0.7071, -0.3, 0.7071, -0.7071, -0.3, 0.7071, -0.7071, -0.3]
        directions_b: [-0.9939, -0.1104, 0.0, -0.1104, -0.9939, 0.0, -0.2032, -0.2032, -0.9578,
                       0.1104, -0.9939, 0.0, 0.9939, -0.1104, 0.0, 0.2032, -0.2032, 0.9578,
                       0.9939, 0.1104, 0.0, 0.1104, 0.9939, 0.0, 0.2032, 0.2032, -0.9578,
                       -0.1104, 0.9939, 0.0, -0.9939, 0.1104, 0.0, -0.2032, 0.2032, 0.9578]
        min_n: 1.0e-6                              # Table 1: range 1-100 uN
        max_n: 1.0e-4
        resolution_n: 1.0e-7                       # Table 1: 0.1 uN
        misalignment_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                                                   # per thruster, the rotation (vector) from its
                                                   # design direction to the mounted one
        gain: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
                                                   # per thruster, delivered / commanded thrust
        noise_asd_n: 1.0e-7                        # Table 1: 0.1 uN/rtHz per thruster
      srp:
        area_m2: 3.0                               # sunlit deck (~2 m diameter); assumed
        reflectivity: 0.3                          # assumed
        cop_offset_b_m: [0.01, -0.01, 0.02]        # centre of pressure offset from the platform CoM; assumed
        intensity_noise_asd_rel: 1.0e-3            # solar irradiance fluctuation dS/S [1/rtHz], white; LISA models
                                                   # ~1.3e-3 (f/1 mHz)^(-1/3) (LISA Science Requirements), flat here
    payload:
      laser_power_w: 2.0           # emitted power (LISA/Taiji class 1-2 W)
      wavelength_m: 1.064e-6       # Nd:YAG
      telescope_diameter_m: 0.4    # Taiji telescope aperture (0.4 m class)
      beam_waist_m: 0.17           # waist at the telescope: divergence lambda/(pi w0) = 2.0 µrad,
                                   # the reference paper's "about 2 µrad"
      paam_range_rad: 5.0e-5       # PAAM angle range (PAA is a few µrad); assumed
