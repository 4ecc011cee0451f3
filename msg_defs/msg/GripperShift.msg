# A shift of the gripper target, u_{t+1} = u_t + (dx, dy, dz), yaw_{t+1} = yaw_t + dyaw.
# Published by the agent on `gripper_shift`, consumed by the simulator (or a real arm driver).
#
# header.frame_id: the frame the shift is expressed in. Empty or the simulator's
#   `world_frame` parameter (default "world"); any other frame is rejected.
# step: the index of the observation this command answers (observations are numbered
#   from 1 in each episode; 0 means "the latest observation, whatever it is").
#   A lockstep simulator rejects a command whose step is neither 0 nor its current step.
std_msgs/Header header
uint64 step
float64 dx    # metres, world frame
float64 dy    # metres, world frame
float64 dz    # metres, world frame
float64 dyaw  # radians, about the world z axis
