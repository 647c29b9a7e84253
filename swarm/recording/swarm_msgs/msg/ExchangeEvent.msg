std_msgs/Header header
int64 tick
string role                 # asker, peer or death
int32 peers
float64[] before
float64[] after
float64[] weights
int32 dropped
