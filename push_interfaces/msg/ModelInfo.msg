# The forward model that model_server serves, on /forward_model/info (latched: a late subscriber
# gets the last announcement). Published at start and after every load, failed loads included.

# stamp: when it was announced; frame_id is empty.
std_msgs/Header header
# Whether a model is being served. False before the first load succeeds.
bool loaded
# The model file (as given in model_server's model_path parameter) and its SHA-256 (hex, 64
# characters): a mirror must load a file with this digest. Empty when nothing is loaded.
string model_path
string sha256
# Load counter: 1 for the first model the server loaded, +1 for each later load.
uint32 version
# The model's kind: "emdn", "gp", "physics", "box2d", "hybrid", ...
string model_kind
# "<model_path> (<model_kind>) v<version>", as the PredictPush answers name it.
string name
# Box half extents [x, y] (m) the model was trained for (the box of its data); NaN when unknown.
float64[2] box_half_extents
# Why the last load failed ("" when it did not).
string error
# The model's own description (hyper-parameters, training data), JSON.
string description
