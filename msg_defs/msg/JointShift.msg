# A shift of joint angles (the Reacher world): q_{t+1} = q_t + shifts.
# step follows the GripperShift rule: the observation index it answers, 0 = latest.
std_msgs/Header header
uint64 step
string[] joint_names   # optional; empty means the world's joint order
float64[] shifts       # radians, one per joint
