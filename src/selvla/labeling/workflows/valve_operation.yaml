# Workflow of the simulated valve-operation task (selvla.sim valve_operation): phases in strict
# order and the informative cameras of each, the simulator's oracle rule.
task: valve_operation
description: Two hoses run into two identical valves; one hose is hot and only the thermal camera shows
  which. The robot first stops at an inspection pose between the valves, then grips the lever on the hot
  side and turns it a quarter turn open, leaves the other valve closed, and finally presses and holds
  the button in front.
phases:
- name: approaching
  behaviour: The robot moves to an inspection pose above and between the two valves, gripper open.
  gripper: open
  movement: horizontal
  cameras: [thermal]
- name: adjusting
  behaviour: The robot moves over to the lever of the valve on the hot side and lowers the open gripper
    onto it.
  gripper: open
  movement: horizontal and down
  cameras: [thermal]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the lever.
  gripper: closing
  movement: none
  cameras: [tactile]
- name: rotating
  behaviour: The robot turns the gripped lever a quarter turn around the valve.
  gripper: closed
  movement: rotation in place
  cameras: [tactile]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the lever go.
  gripper: opening
  movement: none
  cameras: [tactile]
- name: lifting
  behaviour: The robot rises away from the lever with the gripper open.
  gripper: open
  movement: vertical
  cameras: [external]
- name: transporting
  behaviour: The robot closes the gripper and moves above the front button.
  gripper: closing
  movement: horizontal
  cameras: [external]
- name: pressing
  behaviour: The robot pushes the button down with the closed gripper and holds it.
  gripper: closed
  movement: vertical
  cameras: [external, tactile]
