# The pushed object and the pusher: what a graph, or a bag of pushes, is about.
# Published latched (transient local, depth 1) by sim_node on /box/info and recorded into every
# bag; a bag imported from real data (push_dataset import-mit) carries the measured object.
# Models trained on a bag use this box size. See msg_docs/BoxInfo.md.

# frame_id is "box"; stamp is when it was published (or the first push of an imported trial).
std_msgs/Header header

# The object's name: "box" in the simulated worlds, the dataset's shape name ("rect1") for
# imported data.
string name

# Size of the box along its box-frame x, y and z axes, metres (> 0). size_z may be 0 when
# unknown (planar data).
float64 size_x
float64 size_y
float64 size_z

# Radius of the round pusher (the rod or tip), metres (>= 0).
float64 pusher_radius

# Where the data come from, in words: "simulation: world baxter" or "MIT Push dataset (Yu et al.
# 2016): surface plywood, tip speed 100 mm/s".
string source
