"""The project's Fast DDS profile: scripts/env.sh points FASTRTPS_DEFAULT_PROFILES_FILE at it
(keeping a user's own choice), and it gives every service's response writer
time to match a client that has just been discovered (rmw_fastrtps drops the answer otherwise)."""
import os
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "config" / "dds" / "fastdds_profiles.xml"
NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _env_sh_value(**env) -> str:
    base = {k: v for k, v in os.environ.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
    show = '. scripts/env.sh; printf %s "$FASTRTPS_DEFAULT_PROFILES_FILE"'
    out = subprocess.run(["bash", "-c", show],
                         cwd=ROOT, env={**base, **env}, capture_output=True, text=True, check=True)
    return out.stdout


def test_env_sh_points_fast_dds_at_the_project_profile():
    assert Path(_env_sh_value()) == PROFILE
    assert PROFILE.is_file()


def test_env_sh_keeps_a_profile_the_user_chose(tmp_path):
    own = tmp_path / "mine.xml"
    assert _env_sh_value(FASTRTPS_DEFAULT_PROFILES_FILE=str(own)) == str(own)


def test_service_response_writers_wait_seconds_for_a_new_client():
    root = ET.parse(PROFILE).getroot()
    writers = [w for w in root.iterfind("f:profiles/f:data_writer", NS)
               if w.get("profile_name") == "service"]
    assert len(writers) == 1, "rmw_fastrtps reads the service writer QoS from profile 'service'"
    sec = writers[0].find("f:qos/f:reliability/f:max_blocking_time/f:sec", NS)
    assert sec is not None and int(sec.text) >= 1   # the default is 100 ms

