# Run-control status of a node, on /gw/status (reliable, transient local).
std_msgs/Header header        # stamp = simulated time of the node's last completed step

uint8 STATE_READY = 1         # all publishers matched, waiting for the start gate
uint8 STATE_DONE = 2          # processed the final step
uint8 STATE_FAULT = 3         # stopped: see topic and message
uint8 STATE_RESTARTED = 4     # a restarted flight node rebuilding from the checkpoint of step:
                              # every node flushes its shard and answers STATE_FLUSHED
uint8 STATE_FLUSHED = 5       # answer to STATE_RESTARTED (topic: the restarted node): this
                              # node's shard holds every message it has published

string node                   # fully qualified node name, e.g. /sc_a/navigation
string run_id                 # the run the node belongs to (run.id); a status of another run on
                              # the same ROS domain is a fault of every node that sees it
uint8 state
uint64 step
string topic                  # topic the node was waiting on (FAULT)
string message
