std_msgs/Header header
string event                # death or restart
int32 deaths
float64 lifetime
float64 task_points
float64 x
float64 y
