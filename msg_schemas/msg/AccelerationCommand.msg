# A vehicle's answer to one world step (published on /vehicle_<i>/cmd).
std_msgs/Header header
uint32 vehicle_id
uint64 step            # the world step this command answers
float64 acceleration   # m/s^2
# Which law produced it: the scenario's model, or a fallback after a fault
# (for example "ovm" when leader messages went stale).
string mode
