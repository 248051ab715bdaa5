# State of the MPPI planner, published on /planner/status after every change.

# frame_id is "world"; stamp is the node's time at publication.
std_msgs/Header header

# Phases (the value of `phase`).
string PHASE_IDLE = "idle"
string PHASE_PLANNING = "planning"
string PHASE_PUSHING = "pushing"
string PHASE_WAITING_FOR_MODEL = "waiting_for_model"
string PHASE_WAITING_FOR_POSE = "waiting_for_pose"
# No executor (a node subscribing /push_command and publishing /push_result) is matched yet:
# no push is sent until one is.
string PHASE_WAITING_FOR_EXECUTOR = "waiting_for_executor"
string PHASE_REACHED = "reached"
string PHASE_BUDGET_EXHAUSTED = "budget_exhausted"
string PHASE_FAILED = "failed"
# The goal's /push_box client cancelled it (after the push in flight ended).
string PHASE_CANCELLED = "cancelled"
string PHASE_REFUSED_GOAL = "refused_goal"
string phase

# Current goal [x (m), y (m), theta (rad)] in the world frame; NaN when there is none.
float64[3] goal
# The waypoint being followed [x, y, theta] (equals goal when following no waypoints).
float64[3] target
# Index of the target in the waypoint list (0-based); -1 when following no waypoints.
int32 waypoint_index

# Pushes sent for the current goal.
uint32 pushes
# Goal cost of the current box pose: (x - x_goal)^T Q (x - x_goal) with the planner's Q,
# orientation error wrapped to (-pi, pi]. Unitless (m^2 and rad^2 weighted by Q).
float64 cost
# Scalar predicted uncertainty sigma-hat of the last push sent (see msg_docs/PredictPush.md), m.
float64 last_uncertainty
# The model's predicted box pose after the last push sent [x (m), y (m), theta (rad)], world
# frame (the mean of the prediction whose sigma-hat is last_uncertainty); NaN before the first
# push of a goal.
float64[3] predicted_pose
# Wall-clock seconds that planning the last push took (one MPPI control step), s.
float64 plan_time
# Why the phase changed, or what the node is waiting for.
string message
# The model the planner plans with: "<source> <file> v<version>", where source is "mirror"
# (model_server's file, loaded in-process), "service" (/forward_model/predict) or "file"
# (model_path); version counts the models this node has planned with (1 = the first).
string model
