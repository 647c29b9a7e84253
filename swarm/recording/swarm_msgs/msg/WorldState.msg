std_msgs/Header header
string state                # running or ended
int64 tick
int64 seed
float64 dt
string[] robots
string clock
