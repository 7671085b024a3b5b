# Gravitational reference sensor (capacitive) readout of both test masses (paper eq 6):
# measured TM pose relative to the housing = true pose + readout noise.
std_msgs/Header header
uint64 step
TestMassPose[2] tm              # TM1, TM2 measured pose, housing frames
bool valid                      # the unit reports a readout
bool[2] tm_out                  # per test mass: its channel reports nothing (a dropout; valid still true)
