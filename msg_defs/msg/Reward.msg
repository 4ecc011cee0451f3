# State-similarity reward -||z_t - z_goal||^2 of one step.
std_msgs/Header header   # same stamp as the images it was computed from
uint64 step
float64 reward
float64 distance         # ||z_t - z_goal||
