# One straight-line push of the box, expressed in the box frame.
#
# The box frame ("box") has its origin at the box's centre on the table, x along the box's
# length (the side of size_x), y along its width, z up (REP-103). See msg_docs/PushCommand.md
# for which face a direction selects and which end of that face is contact 0, with a sketch.

# frame_id is "box"; stamp is when the command was issued.
std_msgs/Header header

# Identifier chosen by the sender, echoed in the PushResult. 0 means "not set".
# The executor refuses a command whose id equals the id of the push it is running or has just
# finished, so a re-sent message never pushes twice.
uint64 id

# Push direction in the box frame, a unit vector (unitless). A non-unit vector is normalised by
# the executor and the PushResult message says so; a zero vector is refused.
float64 direction_x
float64 direction_y

# Where the pusher touches the selected face: 0 and 1 are its two corners (see msg_docs), 0.5 its
# middle. Unitless, in [0, 1].
float64 contact

# How far the pusher travels along the direction after touching the box, in metres (> 0).
float64 push_length
