<!--
  Free scene: the Ned2 on a table, a Hall sensor on a post in front of it, no obstacles.
  World frame = robot base (base_link): z up, x forward; the table top is the plane z = 0.
  The sensor pose is set by twin.model.build_model (default 0.38, 0.08, 0.10 m, axes = world axes); the post is
  resized to reach from the table to the sensor board.
-->
<mujoco model="free">
  <include file="../mjcf/ned2.xml"/>

  <statistic center="0.2 0 0.2" extent="0.8"/>

  <visual>
    <global azimuth="140" elevation="-25"/>
  </visual>

  <worldbody>
    <light pos="0.3 -0.5 1.5" dir="-0.2 0.4 -1" directional="true"/>
    <!-- Optical-table top, 0.9 x 0.9 m, 20 mm thick, its surface at z = 0. -->
    <geom name="table" type="box" size="0.45 0.45 0.01" pos="0.15 0 -0.01" rgba="0.3 0.32 0.35 1"/>
    <!-- Post (12.7 mm optical post) from the table to the sensor board; its length is set from the sensor pose. -->
    <geom name="sensor_post" type="cylinder" size="0.00635 0.0487" pos="0.38 0.08 0.0487" rgba="0.7 0.7 0.72 1"/>
    <body name="sensor_mount" pos="0.38 0.08 0.10">
      <!-- 2GO kit board (about 25 x 14 mm, 1.6 mm PCB) under the TLE493D chip. -->
      <geom name="sensor_board" type="box" size="0.0125 0.007 0.0008" pos="0 0 -0.0018" rgba="0.1 0.45 0.2 1"/>
      <!-- The Hall chip's measurement point and axes: the sensor frame. -->
      <site name="sensor" size="0.002" rgba="1 1 0 1"/>
    </body>
  </worldbody>

  <contact>
    <exclude body1="world" body2="base_link"/>
  </contact>
</mujoco>
