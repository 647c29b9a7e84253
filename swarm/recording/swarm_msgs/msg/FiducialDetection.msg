# One detection of the fiducial finder: a marker, or a robot (id -1, no identity).
string kind      # station_R, station_B, task or robot
int32 id
float64 range    # m, from the robot's centre
float64 bearing  # rad, body frame, positive to the left
