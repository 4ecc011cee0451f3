"""rosbag2 recording and playback with the rosbags library (no ros2 bag needed)."""
