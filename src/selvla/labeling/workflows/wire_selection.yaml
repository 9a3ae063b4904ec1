# Workflow of the simulated wire-selection task (selvla.sim wire_selection): phases in strict
# order and the informative cameras of each, the simulator's oracle rule (it follows the
# decision map, results/decision_map.json: the deciding view is marked where it decides).
task: wire_selection
description: 'Two wires of the same colour lie across a rack and differ by 0.4 mm in diameter; colour
  images cannot tell them apart, the tactile imprint of a grasped wire can. The robot takes the left wire
  first, then the right one; each goes into its bin: the thin wire to the rear bin, the thick wire to
  the front bin. The thickness decides where each wire is carried, so the tactile sensor is informative
  while a wire is transported.'
phases:
- name: approaching
  behaviour: The robot moves above the left wire with the gripper open.
  gripper: open
  movement: horizontal
  cameras: [external]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the left wire and aligns with it.
  gripper: open
  movement: vertical
  cameras: [external]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the left wire.
  gripper: closing
  movement: none
  cameras: [tactile]
- name: lifting
  behaviour: The robot lifts the left wire straight up.
  gripper: closed
  movement: vertical
  cameras: [tactile]
- name: transporting
  behaviour: The robot carries the left wire to its bin (thin → rear, thick → front).
  gripper: closed
  movement: horizontal
  cameras: [external, tactile]
- name: placing
  behaviour: The robot lowers the left wire onto its destination.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the left wire go.
  gripper: opening
  movement: none
  cameras: [external]
- name: approaching
  behaviour: The robot moves above the right wire with the gripper open.
  gripper: open
  movement: horizontal
  cameras: [external]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the right wire and aligns with it.
  gripper: open
  movement: vertical
  cameras: [external]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the right wire.
  gripper: closing
  movement: none
  cameras: [tactile]
- name: lifting
  behaviour: The robot lifts the right wire straight up.
  gripper: closed
  movement: vertical
  cameras: [tactile]
- name: transporting
  behaviour: The robot carries the right wire to its bin (thin → rear, thick → front).
  gripper: closed
  movement: horizontal
  cameras: [external, tactile]
- name: placing
  behaviour: The robot lowers the right wire onto its destination.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the right wire go.
  gripper: opening
  movement: none
  cameras: [external]
