# A beam arriving at one receiving bench (produced by the link-delay node).
bool present                    # laser was on and the receiver lies inside the far-field cone
uint8 from_sc                   # emitting spacecraft (0 = A, 1 = B, 2 = C)
uint8 from_bench                # emitting bench (1 or 2)
builtin_interfaces/Time t_emit  # simulated emission time
float64 light_time_s            # t_arrival - t_emit [s]
float64[3] k_from_i             # unit vector from the receiver towards where the light appears to come from, frame i (aberration included)
float64 offset_rad              # angle between the emitted direction and the emitter->receiver ray (emitter pointing error)
float64 intensity_w_m2          # far-field intensity at the receiver [W/m^2]
