task: toy_pick
description: Pick the warm cube and put it in the bin.
phases:
  - name: approaching
    behaviour: The robot moves above the cubes with the gripper open.
    gripper: open
    movement: horizontal
    cameras: [external, thermal]
  - name: grasping
    behaviour: The robot lowers and closes the gripper on the cube
    gripper: closing
    movement: vertical
    cameras: [tactile]
  - name: transporting
    behaviour: The robot carries the cube to the bin.
    gripper: closed
    movement: horizontal
    cameras: [external]
  - name: releasing
    behaviour: The robot opens the gripper above the bin.
    gripper: opening
    movement: none
    cameras: []
  - name: approaching
    behaviour: The robot returns above the cubes.
    gripper: open
    movement: horizontal
    cameras: [external]
