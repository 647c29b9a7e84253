std_msgs/Header header
bool in_area
bool working
float64 points   # task points since the last restart
