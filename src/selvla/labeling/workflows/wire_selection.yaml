# Workflow of the simulated wire-selection task (selvla.sim wire_selection): phases in strict
# order and the informative cameras of each, the simulator's oracle rule.
task: wire_selection
description: 'Two wires of the same colour differ slightly in thickness; colour images cannot tell them
  apart, the tactile imprint of a grasped wire can. Each wire goes into its bin: the thin wire to the
  rear bin, the thick wire to the front bin.'
phases:
- name: approaching
  behaviour: The robot moves above the first wire with the gripper open.
  gripper: open
  movement: horizontal
  cameras: [external]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the first wire and aligns with it.
  gripper: open
  movement: vertical
  cameras: [external]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the first wire.
  gripper: closing
  movement: none
  cameras: [tactile]
- name: lifting
  behaviour: The robot lifts the first wire straight up.
  gripper: closed
  movement: vertical
  cameras: [tactile]
- name: transporting
  behaviour: The robot carries the first wire to its bin (thin → rear, thick → front).
  gripper: closed
  movement: horizontal
  cameras: [external]
- name: placing
  behaviour: The robot lowers the first wire onto its destination.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the first wire go.
  gripper: opening
  movement: none
  cameras: [external]
- name: approaching
  behaviour: The robot moves above the second wire with the gripper open.
  gripper: open
  movement: horizontal
  cameras: [external]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the second wire and aligns with it.
  gripper: open
  movement: vertical
  cameras: [external]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the second wire.
  gripper: closing
  movement: none
  cameras: [tactile]
- name: lifting
  behaviour: The robot lifts the second wire straight up.
  gripper: closed
  movement: vertical
  cameras: [tactile]
- name: transporting
  behaviour: The robot carries the second wire to its bin (thin → rear, thick → front).
  gripper: closed
  movement: horizontal
  cameras: [external]
- name: placing
  behaviour: The robot lowers the second wire onto its destination.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the second wire go.
  gripper: opening
  movement: none
  cameras: [external]
