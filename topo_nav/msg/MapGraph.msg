# A topological map's graph (topo_nav.records.MapRecord).
std_msgs/Header header
string[] node_ids
string[] posed_nodes     # nodes whose taught pose is known
float64[] node_poses     # x, y, z, yaw per posed node, row-major
string[] edge_from
string[] edge_to
string[] loop_closure_from
string[] loop_closure_to
