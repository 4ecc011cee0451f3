# Episode boundaries, published on `episode_events` (reliable, transient-local, depth 10).
uint8 EVENT_STARTED = 0
uint8 EVENT_SUCCEEDED = 1
uint8 EVENT_FAILED = 2
uint8 EVENT_TRUNCATED = 3

std_msgs/Header header
uint8 event
uint64 episode_id
uint64 seed
string world
string task
string layout
uint32 tower_height
uint64 steps                 # observations in the episode so far
float64 block_displacement   # metres, at the time of the event
string reason
bool success                 # on an end event: the task's judgement (a reach task truncated at the goal succeeds)
