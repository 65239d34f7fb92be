# The background traffic of a SUMO world at one step (/world/traffic): one entry per vehicle
# that is not a platoon member, in the same order in every array.
std_msgs/Header header
uint64 step
string[] ids             # SUMO vehicle ids
string[] lanes           # SUMO lane ids (edge_index; index 0 is the rightmost lane)
float64[] lane_position  # m from the lane's start to the front bumper
float64[] x              # network coordinates of the front bumper (m)
float64[] y
float64[] speed          # m/s
