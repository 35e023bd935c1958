#!/usr/bin/env bash
# The Cortex-M4F board image as an image that sets obstacles links it: dsm_controller_set_obstacles kept as a
# root (it pulls the avoidance stage and the goal check the tick reaches through pointers). Prints the flash
# (text + .data) and static RAM of that image and the stage's own text (bench/m4_relink.sh).
exec bash "$(dirname "$0")/m4_relink.sh" "the avoidance stage" dsm_obstacle.c dsm_controller_set_obstacles
