# Wall segments of a world's floor plan, extruded to height (topo_nav.records.WorldRecord).
std_msgs/Header header
string world
uint8 dim
float64 height
geometry_msgs/Point[] starts
geometry_msgs/Point[] ends
