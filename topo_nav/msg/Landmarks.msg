# Landmark points of a simulated world (topo_nav.records.WorldRecord).
std_msgs/Header header
string world
uint8 dim
geometry_msgs/Point[] points
