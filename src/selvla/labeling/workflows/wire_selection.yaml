task: wire_selection
description: >
  Two batteries look identical; one is overheated. The normal battery goes onto the conveyor
  belt and the overheated one into the discard bin. Only the thermal camera tells them apart.
phases:
  - name: approaching
    behaviour: The robot moves above the batteries with the gripper open, looking for the normal one.
    gripper: open
    movement: horizontal
    cameras: [external, thermal]
  - name: grasping
    behaviour: The robot lowers onto the chosen battery and closes the gripper on it.
    gripper: closing
    movement: vertical
    cameras: []
  - name: transporting
    behaviour: The robot carries the battery to its destination.
    gripper: closed
    movement: horizontal
    cameras: [external]
  - name: releasing
    behaviour: The robot opens the gripper to let the battery go.
    gripper: opening
    movement: none
    cameras: []
