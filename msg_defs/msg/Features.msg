# The hand-crafted observation vector of one simulation step.
# space: "all" | "none" | "sens" | "sens_no_gr" (see docs/interfaces.md for the layout).
# The length of `data` is fixed for every space but "all", whose length is 10 + 7 * n_blocks.
std_msgs/Header header
uint64 step
uint64 episode_id
string space
float32[] data
