# The outcome of one PushCommand, published by the executor on /push_result.

# frame_id is "world"; stamp is when the box had settled after the push (or when it was refused).
std_msgs/Header header

# Status codes.
uint8 STATUS_SUCCESS = 0
# The command was malformed (non-finite value, zero direction, contact outside [0, 1], ...).
uint8 STATUS_INVALID_COMMAND = 1
# A push was still running; the command was refused, not queued.
uint8 STATUS_BUSY = 2
# No inverse-kinematics solution within tolerance for a waypoint; the box was not touched.
uint8 STATUS_IK_FAILED = 3
# A waypoint lies outside the arm's configured Cartesian workspace; the box was not touched.
uint8 STATUS_OUT_OF_WORKSPACE = 4
# The box left the table (fell off) during the push.
uint8 STATUS_BOX_OFF_TABLE = 5
# The arm did not finish its trajectory in time, or no box pose was available.
uint8 STATUS_EXECUTION_FAILED = 6
# The same command id was received twice; the second copy was not executed.
uint8 STATUS_DUPLICATE = 7

# The command this result answers, as received (before normalisation).
PushCommand command

# Box pose before the push and after the box settled: [x (m), y (m), theta (rad)] in the world
# frame, theta = yaw about +z in (-pi, pi]. For a refused command both hold the pose at refusal.
float64[3] pose_before
float64[3] pose_after

# True if and only if status == STATUS_SUCCESS: the push was executed and the box is on the table.
bool success
uint8 status
# Why not, or notes on a success (for example "direction normalised from length 2.000").
string message
