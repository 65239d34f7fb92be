"""The paper's models, ROS-free: optimal velocity functions, control laws, integrator, channel."""
