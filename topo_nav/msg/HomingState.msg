# One control cycle of bearing-only homing (topo_nav.records.CycleRecord).
# Vectors are in the robot frame (REP 103: x forward, y left, z up).
std_msgs/Header header
uint32 sequence          # cycle count over the whole run (monotonic)
uint32 trial             # trial index (Monte-Carlo runs), 0 otherwise
uint32 cycle             # cycle index as the loop counts it
string target_node       # map node homed to; empty in plain homing
uint32 matches           # feature matches against the target snapshot
uint32 inliers           # matches kept by outlier rejection
float64[] errors_rad     # separation-angle errors beta_k - beta*_k
float64 rms_error_rad    # RMS of errors_rad
float64[] homing_vector  # V, length dim
float64[] step           # commanded displacement, length dim
float64 distance_to_goal # ground truth; NaN when unknown
uint8 dim                # 2 or 3
float64[] bearings       # bearings used, row-major (count x dim)
int64[] landmark_ids     # world landmarks picked this cycle (landmark simulation)
