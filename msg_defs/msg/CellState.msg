# Ground truth of one simulation step (for agents trained on features, and for evaluation).
uint8 STATUS_RUNNING = 0
uint8 STATUS_SUCCESS = 1
uint8 STATUS_FAILURE = 2
uint8 STATUS_TRUNCATED = 3

std_msgs/Header header           # stamp = simulation time of this step; frame_id = world frame
uint64 step                      # observation index in this episode, from 1 (reset gives step 1)
uint64 episode_id                # counts episodes since the node started, from 1
uint64 seed                      # the seed that drew this episode
string world                     # "kuka" | "reacher"
string task                      # "pick" | "place" | "reach"
string layout                    # "tower" | "row" | "absolute" | "relative" | ...
uint32 tower_height

geometry_msgs/Pose gripper_pose  # grasp point X_grip (parameter grasp_point: link or fingers, kuka_sim/kuka.py)
float64 gripper_yaw              # radians
geometry_msgs/Point goal         # X_goal, world frame
geometry_msgs/Pose[] block_poses # every block, in spawn order
int32 goal_block                 # index into block_poses of the goal/held block, -1 if none
bool grasped                     # the goal block is held by the gripper
float64[] joint_positions        # Reacher: joint angles; Kuka: arm joints

uint8 status                     # STATUS_*
string status_reason             # why the episode ended, empty while running
float64 reward                   # hand-crafted reward of this step (eq. 3.8)
float64 block_displacement       # sum of distances the non-goal blocks moved since reset, metres
uint32 rejected_commands         # commands refused since the node started
