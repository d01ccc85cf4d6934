<!--
  Differential-drive wheeled robot, hand-readable.

  A round chassis (radius covers the wheels, so robot-robot contact is
  chassis-chassis only) on a free joint; two sphere wheels on hinges driven by
  velocity actuators with force limits; two frictionless casters, front and
  back (one caster tips the robot when braking). Sphere wheels touch the floor
  at one point each, so a resting robot has 4 contacts.

  Contact bits (contype / conaffinity):
    1  floor            the floor collides with wheels and casters only
    2  body             chassis, walls, obstacles collide with each other
    4  rolling          wheels and casters collide with the floor only
  Geom groups: 0 = opaque to sight rays (walls, obstacles, wrecks),
  1 = living chassis (transparent to sight), 2 = floor, 3 = running gear.

  Unit types rescale chassis, mass, top wheel speed and torque when the arena
  is built (hgap_mj/sim/units.py); this file holds the trooper's values.
-->
<mujoco model="diffdrive">
  <default>
    <default class="robot">
      <default class="chassis">
        <geom type="cylinder" size="0.15 0.04" pos="0 0 0.03" mass="2.5"
              contype="2" conaffinity="2" group="1" condim="3" friction="0.6 0.005 0.0001"/>
      </default>
      <default class="wheel">
        <joint type="hinge" axis="0 1 0" damping="0.002" armature="0.0005"/>
        <geom type="sphere" size="0.05" mass="0.2" contype="4" conaffinity="1"
              group="3" condim="3" friction="1.0 0.005 0.0001"/>
      </default>
      <default class="caster">
        <!-- priority makes the caster's zero friction win over the floor's -->
        <geom type="sphere" size="0.02" mass="0.05" contype="4" conaffinity="1"
              group="3" condim="1" priority="1" friction="0 0 0"/>
      </default>
      <default class="drive">
        <!-- ctrl is wheel angular velocity (rad/s); the builder sets ctrlrange per unit -->
        <velocity kv="1.0" ctrllimited="true" ctrlrange="-10 10"
                  forcelimited="true" forcerange="-0.3 0.3"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- body origin at wheel-axle height: wheel radius above the floor -->
    <body name="chassis" childclass="robot">
      <geom name="chassis" class="chassis"/>
      <site name="sensor" pos="0 0 0.03" size="0.01" group="4"/>
      <body name="wheel_left" pos="0 0.11 0">
        <joint name="wheel_left" class="wheel"/>
        <geom name="wheel_left" class="wheel"/>
      </body>
      <body name="wheel_right" pos="0 -0.11 0">
        <joint name="wheel_right" class="wheel"/>
        <geom name="wheel_right" class="wheel"/>
      </body>
      <geom name="caster_front" class="caster" pos="0.11 0 -0.03"/>
      <geom name="caster_back" class="caster" pos="-0.11 0 -0.03"/>
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_left" joint="wheel_left" class="drive"/>
    <velocity name="wheel_right" joint="wheel_right" class="drive"/>
  </actuator>
</mujoco>
