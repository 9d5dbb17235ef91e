<!--
  magtwin magnet tool, attached at the Ned2's tool_link site (x = approach = magnetisation axis).
  Only the frame layout lives here; sizes and masses come from the tool config (assets/tools/*.toml) and are
  filled in by twin.model.build_model: the flange and shaft of the holder, one geom per magnet of the stack,
  and the position of the "magnet" site at the centre of the stack.
-->
<mujoco model="magnet_tool">
  <compiler angle="radian"/>
  <default>
    <default class="tool">
      <geom type="cylinder" contype="1" conaffinity="1" group="0"/>
      <default class="holder">
        <geom rgba="0.95 0.95 0.9 1"/>
      </default>
      <default class="magnet">
        <geom rgba="0.55 0.57 0.62 1"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="magnet_tool" childclass="tool">
      <!-- filled in: geom flange, geom shaft, geom magnet_0 .. magnet_{n-1} (cylinders along x) -->
      <site name="magnet" size="0.003" rgba="0.9 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
