# State of one laser link's acquisition, as seen by one spacecraft. Published on every
# state change (and once at start).
std_msgs/Header header
uint64 step

uint8 STATE_IDLE = 0          # waiting for its turn in the arm sequence
uint8 STATE_PRE_POINTING = 1  # slewing to the ground-navigation direction
uint8 STATE_SCANNING = 2      # transmitter: spiral scan of the uncertainty cone
uint8 STATE_STARING = 3       # receiver: laser off, waiting for a CCD detection
uint8 STATE_CCD_ALIGN = 4     # aligning the optical axis with the CCD measurement
uint8 STATE_ROUGH = 5         # rough correction (beams switched in turn) into the QPD field
uint8 STATE_FINE = 6          # fine correction on QPD/DWS
uint8 STATE_TRACKING = 7      # link established, tracking with PAA compensation
uint8 STATE_FAILED = 8        # not found within the scan; retry policy applies

string link                   # e.g. "A-B"
uint8 bench                   # local bench serving this link (1 or 2)
uint8 role                    # 0 = transmitter (scans), 1 = receiver (stares)
uint8 state
string state_name
uint32 attempt                # 1 for the first attempt, incremented on retry
string reason                 # why the last transition happened
