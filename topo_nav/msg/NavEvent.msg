# Something that happened in a run (topo_nav.records.EventRecord).
std_msgs/Header header
string kind       # run_start, run_end, trial_start, trial_end, leg_start, arrival, lost, bridge,
                  # relocalised, replanned, edge_failed, keyframe, loop_closure, info
string level      # debug, info, warn, error
string text
string data_json  # small JSON object of extras (node ids, counts)
