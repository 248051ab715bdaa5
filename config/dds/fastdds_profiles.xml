<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profiles of the push_planner graph (rmw_fastrtps_cpp), loaded through
  FASTRTPS_DEFAULT_PROFILES_FILE, which scripts/env.sh points here unless it is set already.

  A service's response writer is matched to a client's response reader by discovery. When a
  request arrives before that match (a client that calls the moment wait_for_service returns,
  on a freshly started node, on a loaded machine), rmw_fastrtps waits for the match for the
  writer's reliability max_blocking_time, 100 ms by default, and then drops the response with
  "failed to send response (timeout): client will not receive response". The client then waits
  for its own timeout. rmw_fastrtps reads the writer QoS of every service from the profile
  named "service" (ros2/rmw_fastrtps#704): give the match 5 s. The wait happens only while the
  client's reader is unmatched; a matched or departed client is answered (or skipped) at once.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="service">
      <qos>
        <reliability>
          <max_blocking_time>
            <sec>5</sec>
          </max_blocking_time>
        </reliability>
      </qos>
    </data_writer>
  </profiles>
</dds>
