"""Bringing users' motion in: BVH files read (bvh.py), mapped onto a character's bodies (maps.py),
retargeted by inverse kinematics (retarget.py) and written as a clip every tracking task reads
(clip_files.py); `choreograph clip import` and `clip show` (command.py)."""
