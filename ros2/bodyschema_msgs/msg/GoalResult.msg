# The answer to one goal sent to the bodyschema ROS 2 node (on /bodyschema/goal_result):
# whether the body planned it and why not, and, when the node executes through a
# control_msgs/action/FollowJointTrajectory action, how the execution ended.

uint8 PLAN_REACHED=0                # the motion was published (and sent, when executing)
uint8 PLAN_UNREACHABLE=1            # out of reach: the body's best stays too far away
uint8 PLAN_OUTSIDE_LEARNT_VOLUME=2  # outside the volume the schema was learnt in
uint8 PLAN_REJECTED=3               # a bad goal (frame, value) or no usable joint state
uint8 PLAN_UNSURE=4                 # reached in the body model and published (sent, when
                                    # executing), but the schema is unsure there: its 95 %
                                    # error at the goal exceeds the tolerance (see reason)

uint8 EXECUTION_NONE=0              # not executed (no action, or not planned)
uint8 EXECUTION_SUCCEEDED=1         # the controller executed the motion
uint8 EXECUTION_ABORTED=2           # the controller aborted it: see error_code, error_string
uint8 EXECUTION_GOAL_REJECTED=3     # the controller refused the goal
uint8 EXECUTION_TIMED_OUT=4         # the controller did not answer in time
uint8 EXECUTION_CANCELED=5          # cancelled: a newer goal, /bodyschema/cancel, or the controller
uint8 EXECUTION_FAILED=6            # the node could not send the goal or read the answer

# stamp: the goal's own (match the answer to the goal by it); frame_id: the robot's root frame
std_msgs/Header header
# the topic the goal came on (/bodyschema/goal, /bodyschema/pose_goal)
string goal_topic
uint8 plan
# the goal's field at fault (point.x, header.frame_id, joint_states.name); empty when planned
string field
# why it was not planned, or why the schema is unsure (PLAN_UNSURE); empty when planned surely
string reason
# from the goal's arrival to its motion published or sent to the controller (s); 0 when none
float64 send_s
uint8 execution
# the FollowJointTrajectory action the motion went to; empty when none
string action
# the controller's result: FollowJointTrajectory's error_code (0 when it gave none) and error_string
int32 error_code
string error_string
# the node's words on how the execution ended
string execution_reason
# feedback messages the controller sent for this goal, and the largest |position error| in
# them (rad or m) with its joint
uint32 feedback_count
float64 largest_error
string largest_error_joint
# the error the schema expects of the goal's point at the final posture (m): 1σ and the 95 %
# radius, and the tolerance that radius is judged against (the reach tolerance); NaN when the
# schema carries no posterior (an MLP, the exact body) or the goal was not planned
float64 expected_error
float64 expected_error_95
float64 tolerance
