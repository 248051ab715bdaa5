# One straight push of the box by a round pusher, expressed in the box frame.
#
# The box frame ("box") has its origin at the box's centre on the table, x along the box's
# length (the side of size_x), y along its width, z up (REP-103). See msg_docs/PushCommand.md
# for the faces, which end of a face is contact 0, the push angle and a sketch.

# frame_id is "box"; stamp is when the command was issued.
std_msgs/Header header

# Identifier chosen by the sender, echoed in the PushResult. 0 means "not set".
# The executor refuses a command whose id equals the id of the push it is running or has just
# finished, so a re-sent message never pushes twice.
uint64 id

# Which face the pusher pushes. FACE_IMPLIED (0, what a message built without setting it holds)
# keeps the first convention of this message: the face is the one the ray from the box centre
# along -direction leaves through, so no push more than about 45 deg off a face's normal can be
# written. With a face given, the direction may point anywhere into that face, up to 85 deg off
# its inward normal.
uint8 FACE_IMPLIED = 0
uint8 FACE_MINUS_X = 1
uint8 FACE_MINUS_Y = 2
uint8 FACE_PLUS_X = 3
uint8 FACE_PLUS_Y = 4
uint8 face

# Push direction in the box frame, a unit vector (unitless). A non-unit vector is normalised by
# the executor and the PushResult message says so; a zero vector, or one that does not point
# into the face (more than 85 deg off its inward normal), is refused.
float64 direction_x
float64 direction_y

# Where the pusher touches the face: 0 and 1 are its two corners (see msg_docs), 0.5 its
# middle. Unitless, in [0, 1]. The pusher's surface touches the face there: its centre runs
# one pusher radius outside the face.
float64 contact

# How far the pusher's centre travels along the direction after touching the box, in metres (> 0).
float64 push_length
