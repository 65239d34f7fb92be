# The true state of every vehicle at one world step (published on /world/states).
# Arrays are indexed by vehicle: element k-1 is vehicle k; vehicle N is the leader.
std_msgs/Header header
uint64 step
uint32[] vehicle_id
float64[] position      # m, unwrapped
float64[] velocity      # m/s
float64[] acceleration  # m/s^2 applied from this step to the next
