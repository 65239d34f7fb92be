# Something that happened in the run (published on /world/events).
uint8 COLLISION = 0
uint8 DISTURBANCE = 1
uint8 FAULT = 2
uint8 REACTION = 3
uint8 INFO = 4
uint8 TRAFFIC = 5      # SUMO's background traffic: cut_in, cut_out
std_msgs/Header header
uint64 step
uint8 category
string kind          # short machine name, e.g. "collision", "set_velocity", "kill_vehicle"
uint32 vehicle_id    # 0 when the event concerns no single vehicle
float64 value        # kind-specific number (headway, velocity, delay ...); NaN when unused
string detail        # human-readable one-liner
