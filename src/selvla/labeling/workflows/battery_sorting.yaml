# Workflow of the simulated battery-sorting task (selvla.sim battery_sorting): phases in strict
# order and the informative cameras of each, the simulator's oracle rule (it follows the
# decision map, results/decision_map.json: the deciding view is marked where it decides).
task: battery_sorting
description: 'Two batteries look identical in colour images; one is overheated and only the thermal camera
  shows which. The robot picks the left battery first, then the right one: the normal battery goes onto
  the conveyor belt, the overheated one into the discard bin. The heat decides where each battery is
  carried, so the thermal camera is informative while a battery is transported.'
phases:
- name: approaching
  behaviour: The robot moves above the left battery with the gripper open.
  gripper: open
  movement: horizontal
  cameras: [thermal]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the left battery and aligns with it.
  gripper: open
  movement: vertical
  cameras: [thermal]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the left battery.
  gripper: closing
  movement: none
  cameras: [external]
- name: lifting
  behaviour: The robot lifts the left battery straight up.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: transporting
  behaviour: The robot carries the left battery to the conveyor (normal battery) or to the discard bin
    (hot battery).
  gripper: closed
  movement: horizontal
  cameras: [external, thermal]
- name: placing
  behaviour: The robot lowers the left battery onto its destination.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the left battery go.
  gripper: opening
  movement: none
  cameras: [external]
- name: approaching
  behaviour: The robot moves above the right battery with the gripper open.
  gripper: open
  movement: horizontal
  cameras: [thermal]
- name: adjusting
  behaviour: The robot lowers the open gripper onto the right battery and aligns with it.
  gripper: open
  movement: vertical
  cameras: [thermal]
- name: grasping
  behaviour: The arm stays still while the gripper closes on the right battery.
  gripper: closing
  movement: none
  cameras: [external]
- name: lifting
  behaviour: The robot lifts the right battery straight up.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: transporting
  behaviour: The robot carries the right battery to the conveyor (normal battery) or to the discard bin
    (hot battery).
  gripper: closed
  movement: horizontal
  cameras: [external, thermal]
- name: placing
  behaviour: The robot lowers the right battery onto its destination.
  gripper: closed
  movement: vertical
  cameras: [external]
- name: releasing
  behaviour: The arm stays still while the gripper opens and lets the right battery go.
  gripper: opening
  movement: none
  cameras: [external]
