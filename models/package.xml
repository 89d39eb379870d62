<?xml version="1.0"?>
<!-- Makes this folder the ROS-style package "ramo_drake", so that models are named
     package://ramo_drake/FILE in scenarios and never fetched from the network. -->
<package format="2">
  <name>ramo_drake</name>
  <version>0.1.0</version>
  <description>Models shipped with ramo-drake: robot, suction tool, demonstrations, learned motion models.</description>
  <maintainer email="ramo-drake@localhost">ramo-drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
