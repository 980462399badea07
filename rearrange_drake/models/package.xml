<?xml version="1.0"?>
<package format="2">
  <name>rearrange_drake</name>
  <version>0.1.0</version>
  <description>Robot, gripper, table and object models of rearrange-drake.</description>
  <maintainer email="dev@rearrange-drake">rearrange-drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
