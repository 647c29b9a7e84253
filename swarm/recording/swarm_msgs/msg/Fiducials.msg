std_msgs/Header header
swarm_msgs/FiducialDetection[] detections
