std_msgs/Header header
bool alive
float64 lifetime            # s since the last restart
float64 task_points         # since the last restart
int32 deaths
float64 total_task_points
float64 x
float64 y
float64 yaw
float64[] levels            # R, B in [0, 1]
bool commanded
