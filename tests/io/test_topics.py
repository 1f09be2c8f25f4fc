import pytest

from holodex_cli.errors import InputError, UsageError
from holodex_cli.io.mcap_source import McapRecording
from holodex_cli.io.topics import camera_names, first_component, select_topics
from tests.io.recordings import Cam, Spec, write_recording


def _rec(tmp_path, spec):
    return McapRecording(write_recording(tmp_path / "r.mcap", spec))


def test_camera_names_first_component_unique():
    assert first_component("/cam_1/color/image_raw/compressed") == "cam_1"
    assert first_component("camera") == "camera"
    assert camera_names(["/cam_1/color/image_raw", "/cam_2/color/image_raw"]) == ["cam_1", "cam_2"]
    assert camera_names(["/camera/left/image", "/camera/right/image", "/wrist/image"]) == \
        ["camera_left", "camera_right", "wrist"]
    assert camera_names(["/a b/x", "/c:d"]) == ["a_b", "c_d"]  # safe as file names


def test_auto_detects_cameras_depth_state_and_command_pair(tmp_path):
    spec = Spec(cams=[Cam("/cam_2/color/image_raw/compressed"), Cam("/cam_1/color/image_raw", "rgb8"),
                      Cam("/cam_1/aligned_depth_to_color/image_raw", "16UC1")],
                state_topic="/hand/joint_states", command_topic="/hand/commanded_joint_states", duration=0.5)
    with _rec(tmp_path, spec) as rec:
        sel = select_topics(rec)
    assert [(c.name, c.topic, c.depth_topic) for c in sel.cameras] == [
        ("cam_1", "/cam_1/color/image_raw", "/cam_1/aligned_depth_to_color/image_raw"),
        ("cam_2", "/cam_2/color/image_raw/compressed", None)]
    assert sel.state == "/hand/joint_states" and sel.command == "/hand/commanded_joint_states"
    assert sel.probes["/cam_1/color/image_raw"].encoding == "rgb8"
    assert sel.probes["/cam_2/color/image_raw/compressed"].encoding == "jpeg"


def test_explicit_topics_names_and_no_depth(tmp_path):
    spec = Spec(cams=[Cam("/cam_1/color"), Cam("/cam_1/depth", "32FC1")], duration=0.5)
    with _rec(tmp_path, spec) as rec:
        sel = select_topics(rec, cameras={"/cam_1/color": "front"}, no_depth=True, state="/joint_states")
        assert [(c.name, c.depth_topic) for c in sel.cameras] == [("front", None)]
        sel = select_topics(rec, cameras={"/cam_1/color": "front"}, depth={"/cam_1/depth": "front"})
        assert sel.cameras[0].depth_topic == "/cam_1/depth" and sel.command is None
        with pytest.raises(UsageError, match=r"no topic '/nope' in .*r\.mcap; topics: /joint_states "
                                             r"\(sensor_msgs/msg/JointState, \d+ msgs\), /cam_1/color"):
            select_topics(rec, cameras={"/nope": None})
        with pytest.raises(UsageError, match="topic /joint_states is sensor_msgs/msg/JointState, not an image"):
            select_topics(rec, cameras={"/joint_states": None})
        with pytest.raises(UsageError, match=r"topic /cam_1/depth carries depth \(32FC1\); attach it .*`depth`"):
            select_topics(rec, cameras={"/cam_1/depth": None})
        with pytest.raises(UsageError, match="`depth` /cam_1/depth=back: no camera 'back'; cameras: front"):
            select_topics(rec, cameras={"/cam_1/color": "front"}, depth={"/cam_1/depth": "back"})
        with pytest.raises(UsageError, match="topic /cam_1/color is colour"):
            select_topics(rec, cameras={"/cam_1/color": "front"}, depth={"/cam_1/color": "front"})
        with pytest.raises(UsageError, match="topic /cam_1/color is sensor_msgs/msg/CompressedImage, not sensor_msgs/JointState"):
            select_topics(rec, state="/cam_1/color")


def test_ambiguities_list_candidates(tmp_path):
    spec = Spec(cams=[Cam("/cam_1/image_raw", "rgb8"), Cam("/cam_1/image_raw/compressed")], duration=0.5)
    with _rec(tmp_path, spec) as rec:
        with pytest.raises(UsageError, match=r"/cam_1/image_raw and /cam_1/image_raw/compressed look like the "
                                             r"same camera .*`camera` TOPIC\[=NAME\]"):
            select_topics(rec)
    spec = Spec(cams=[Cam("/cam_1/color"), Cam("/cam_1/depth_a", "16UC1"), Cam("/cam_1/depth_b", "16UC1")],
                duration=0.5)
    with McapRecording(write_recording(tmp_path / "d.mcap", spec)) as rec:
        with pytest.raises(UsageError, match="camera cam_1 has several depth topics: /cam_1/depth_a, /cam_1/depth_b"):
            select_topics(rec)
        assert select_topics(rec, no_depth=True).cameras[0].depth_topic is None


def test_several_joint_state_topics_need_a_choice(tmp_path):
    spec = Spec(duration=0.5, state_topic="/left/joint_states", command_topic="/right/joint_states")
    with _rec(tmp_path, spec) as rec:
        with pytest.raises(UsageError, match="several joint state topics .*: /left/joint_states, "
                                             "/right/joint_states; choose one with `state` TOPIC"):
            select_topics(rec)
        sel = select_topics(rec, state="/left/joint_states")
        assert sel.command is None  # the other one has no 'command' in its name
        sel = select_topics(rec, state="/left/joint_states", command="/right/joint_states")
        assert sel.command == "/right/joint_states"


def test_no_images_or_no_states(tmp_path):
    with _rec(tmp_path, Spec(cams=[], duration=0.5)) as rec:
        with pytest.raises(InputError, match=r"no camera images \(sensor_msgs/Image.*\) with messages; topics: "
                                             r"/joint_states"):
            select_topics(rec)
    spec = Spec(cams=[Cam()], duration=0.5, state_topic="/not_joint")
    path = write_recording(tmp_path / "s.mcap", spec)
    with McapRecording(path) as rec:
        assert select_topics(rec).state == "/not_joint"  # any JointState topic name works
