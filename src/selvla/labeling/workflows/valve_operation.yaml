# Workflow of the simulated valve-operation task (selvla.sim valve_operation): phases in strict
# order and the informative cameras of each, the simulator's oracle rule.
task: valve_operation
description: Two hoses each have a valve; one hose is hot and only the thermal camera shows which. The
  robot rotates the valve on the hot side open, leaves the other closed, then holds down the front button.
phases:
- name: approaching
  behaviour: The robot moves above the valves with the gripper open, looking for the hot hose.
  gripper: open
  movement: horizontal
  cameras: [thermal]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the valve handle on the hot side.
  gripper: open
  movement: vertical
  cameras: [thermal]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the valve handle.
  gripper: closing
  movement: none
  cameras: [tactile]
- name: rotating
  behaviour: The robot turns the valve handle while holding it.
  gripper: closed
  movement: rotation
  cameras: [tactile]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the handle go.
  gripper: opening
  movement: none
  cameras: [tactile]
- name: lifting
  behaviour: The robot rises away from the valve.
  gripper: open
  movement: vertical
  cameras: [external]
- name: transporting
  behaviour: The robot moves over to the front button.
  gripper: closed
  movement: horizontal
  cameras: [external]
- name: pressing
  behaviour: The robot pushes the button down and holds it.
  gripper: closed
  movement: vertical
  cameras: [external]
