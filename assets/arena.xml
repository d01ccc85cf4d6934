<!--
  Arena base: floor, light and the defaults for walls and obstacles.
  The builder (hgap_mj/sim/builder.py) sizes the floor and adds walls,
  obstacles and robots from an ArenaSpec.
-->
<mujoco model="arena">
  <compiler angle="radian"/>
  <!-- timestep and integrator are set by the builder from SimConfig -->
  <option integrator="implicitfast" solver="Newton" cone="pyramidal" iterations="20" ls_iterations="10"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <default class="wall">
      <geom type="plane" contype="2" conaffinity="2" group="0" rgba="0.55 0.55 0.6 1"/>
    </default>
    <default class="obstacle">
      <geom contype="2" conaffinity="2" group="0" rgba="0.45 0.4 0.35 1"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="5 5 0.1" contype="1" conaffinity="4"
          group="2" condim="3" friction="1.0 0.005 0.0001" rgba="0.8 0.8 0.78 1"/>
  </worldbody>
</mujoco>
