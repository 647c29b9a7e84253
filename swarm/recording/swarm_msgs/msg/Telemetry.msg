std_msgs/Header header
int64 tick
string mode
int32 state                 # s_R * 3 + s_B
string action
bool decision
float64 reward
float64[] thresholds
float64 expert
float64 epsilon
int64 updates
float64[] q                 # 9 states x 3 actions, row-major
int64 exchanges
bool final
int64 dropped               # samples the agent's process dropped (bad input)
