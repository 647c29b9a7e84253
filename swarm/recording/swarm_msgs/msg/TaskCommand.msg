std_msgs/Header header
int64 tick
bool on
