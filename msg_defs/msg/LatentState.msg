# The encoder mean of the visual observation of one step.
std_msgs/Header header   # same stamp as the images it encodes
uint64 step
float32[] mean
string model_id          # which checkpoint produced it
