# Physical parameters of the spacecraft, shared by the plant (truth) and by the navigation
# and DFACS models. Sources: reference paper Table 1 unless noted.
/**:
  ros__parameters:
    spacecraft:
      mass_kg: 700.0                              # Table 1
      inertia_diag_kgm2: [450.0, 450.0, 450.0]    # Table 1
      mosa:
        inertia_zz_kgm2: 2.0                      # MOSA2 about its pivot (z_b); assumed: ~50 kg
                                                  # assembly, ~0.2 m radius of gyration (LISA MOSA class)
    payload:
      laser_power_w: 2.0           # emitted power (LISA/Taiji class 1-2 W)
      wavelength_m: 1.064e-6       # Nd:YAG
      telescope_diameter_m: 0.4    # Taiji telescope aperture (Taiji-2 design, 0.4 m)
      beam_waist_m: 0.17           # waist at the telescope: divergence lambda/(pi w0) = 2.0 urad,
                                   # the reference paper's "about 2 urad"
