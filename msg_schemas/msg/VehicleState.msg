# One vehicle's kinematic state.
# On /vehicle_<k>/position it is vehicle k's broadcast as the channel delivers it:
# header.stamp is the (simulated) moment the state describes, so a receiver knows its age.
# On /vehicle_<i>/ego_state it is vehicle i's own, undelayed state and the lockstep step trigger.
std_msgs/Header header
uint32 vehicle_id
float64 position      # m, unwrapped (keeps growing on the ring)
float64 velocity      # m/s
float64 acceleration  # m/s^2, the acceleration applied over the step that ended here
float64 command       # m/s^2, the command the vehicle's controller gave for that step (differs under lag)
# World step (slot) at which this copy was published. A receiver in lockstep uses it to
# know that slot `step` of this link is over; it is the receiver's own clock, not the sender's.
uint64 step
