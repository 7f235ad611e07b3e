<!--
  CfOvertake-v0 scene: the ego Crazyflie 2.1 (free body, four rotor actuators) and the
  obstacle drone (same look, moved kinematically as a mocap body), a floor, a target
  marker and a camera that frames the manoeuvre.

  Every physical number below is a placeholder: cf_overtake/envs/model.py overwrites
  mass, inertia, rotor positions, propeller and collision sizes, actuator gains, gears
  and gravity from
  cf_overtake.params.CrazyflieParams when the model is loaded. Element names are
  mirrored in cf_overtake/envs/model.py (keep them in sync).

  Actuator i (rotor Mi, docs/model.md §5) acts at site rotor_i along body z:
    force  = gain * ctrl        with ctrl = (Omega_i / U_max)^2 in [0, 1], gain = Ct U_max^2 (N)
    torque = gear[5] * force    about body z, gear[5] = spin_i * Cd / Ct (m)
  so the wrench is exactly Ct Omega^2 and +-Cd Omega^2 of cf_overtake.dynamics.
-->
<mujoco model="cf_overtake">
  <compiler angle="radian" autolimits="true"/>
  <!-- Euler with nstep substeps per env step: ~4x faster than RK4 and within 1 cm
       of the CasADi RK4 model over 0.5 s (tests/test_env_physics.py).
       Contacts are not simulated: any contact (drone-drone, drone-floor) ends the
       episode, so the env detects them with mj_geomDistance at the control rate
       instead, which saves ~40 % of the physics time. -->
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81" density="0" viscosity="0">
    <flag contact="disable" constraint="disable" equality="disable" frictionloss="disable"
          limit="disable" spring="disable" damper="disable" sensor="disable"
          warmstart="disable" midphase="disable" eulerdamp="disable"/>
  </option>

  <visual>
    <!-- Fast offscreen rendering (docs/software.md §3): no multisampling, no shadows. -->
    <quality offsamples="0" shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6" specular="0 0 0"/>
    <map znear="0.01"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.15 0.2 0.3"
             width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.77"
             width="64" height="64"/>
    <material name="floor" texture="grid" texrepeat="6 6"/>
    <material name="ego_frame" rgba="0.15 0.35 0.85 1"/>
    <material name="obstacle_frame" rgba="0.85 0.25 0.15 1"/>
    <material name="motor" rgba="0.2 0.2 0.2 1"/>
    <material name="prop" rgba="0.9 0.9 0.9 0.55"/>
  </asset>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" mass="0"/>
    </default>
    <default class="collision">
      <!-- One flat cylinder per drone, centred on its centre of mass: radius d + prop
           radius (to the propeller tips), so the two touch only closer than 3d.
           Both sizes are written from cf_overtake.params at load. -->
      <geom type="cylinder" size="0.0685 0.005" contype="1" conaffinity="1" group="3"
            rgba="1 1 1 0" mass="0"/>
    </default>
    <default class="rotor">
      <general dyntype="none" gaintype="fixed" biastype="none" ctrlrange="0 1" gainprm="0.1573"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0.5 0.5 4" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>
    <!-- Looks at (0.5, 0.5, 0.72), the middle of the default start -> target line. -->
    <camera name="overview" pos="1.75 -0.95 1.45"
            xyaxes="0.7574 0.6529 0 -0.2326 0.2699 0.9344" fovy="55"/>

    <!-- The ego drone: a free rigid body, centre of mass at the body origin. -->
    <body name="ego" pos="0 0 0.5">
      <freejoint name="ego_free"/>
      <inertial pos="0 0 0" mass="0.031" diaginertia="1.395e-5 1.395e-5 2.173e-5"/>
      <geom name="ego_collision" class="collision"/>
      <geom name="ego_hull" class="visual" type="box" size="0.016 0.016 0.004" material="ego_frame"/>
      <geom name="ego_arm1" class="visual" type="capsule" size="0.003" fromto="0 0 0 0.0325 -0.0325 0" material="ego_frame"/>
      <geom name="ego_arm2" class="visual" type="capsule" size="0.003" fromto="0 0 0 -0.0325 -0.0325 0" material="ego_frame"/>
      <geom name="ego_arm3" class="visual" type="capsule" size="0.003" fromto="0 0 0 -0.0325 0.0325 0" material="ego_frame"/>
      <geom name="ego_arm4" class="visual" type="capsule" size="0.003" fromto="0 0 0 0.0325 0.0325 0" material="ego_frame"/>
      <geom name="ego_motor1" class="visual" type="cylinder" size="0.004 0.005" pos="0.0325 -0.0325 0.002" material="motor"/>
      <geom name="ego_motor2" class="visual" type="cylinder" size="0.004 0.005" pos="-0.0325 -0.0325 0.002" material="motor"/>
      <geom name="ego_motor3" class="visual" type="cylinder" size="0.004 0.005" pos="-0.0325 0.0325 0.002" material="motor"/>
      <geom name="ego_motor4" class="visual" type="cylinder" size="0.004 0.005" pos="0.0325 0.0325 0.002" material="motor"/>
      <geom name="ego_prop1" class="visual" type="cylinder" size="0.0225 0.0008" pos="0.0325 -0.0325 0.008" material="prop"/>
      <geom name="ego_prop2" class="visual" type="cylinder" size="0.0225 0.0008" pos="-0.0325 -0.0325 0.008" material="prop"/>
      <geom name="ego_prop3" class="visual" type="cylinder" size="0.0225 0.0008" pos="-0.0325 0.0325 0.008" material="prop"/>
      <geom name="ego_prop4" class="visual" type="cylinder" size="0.0225 0.0008" pos="0.0325 0.0325 0.008" material="prop"/>
      <site name="rotor1" pos="0.0325 -0.0325 0" size="0.002"/>
      <site name="rotor2" pos="-0.0325 -0.0325 0" size="0.002"/>
      <site name="rotor3" pos="-0.0325 0.0325 0" size="0.002"/>
      <site name="rotor4" pos="0.0325 0.0325 0" size="0.002"/>
    </body>

    <!-- The obstacle drone: same look, moved kinematically. -->
    <body name="obstacle" mocap="true" pos="0.5 0.5 0.5">
      <geom name="obstacle_collision" class="collision"/>
      <geom name="obstacle_hull" class="visual" type="box" size="0.016 0.016 0.004" material="obstacle_frame"/>
      <geom name="obstacle_arm1" class="visual" type="capsule" size="0.003" fromto="0 0 0 0.0325 -0.0325 0" material="obstacle_frame"/>
      <geom name="obstacle_arm2" class="visual" type="capsule" size="0.003" fromto="0 0 0 -0.0325 -0.0325 0" material="obstacle_frame"/>
      <geom name="obstacle_arm3" class="visual" type="capsule" size="0.003" fromto="0 0 0 -0.0325 0.0325 0" material="obstacle_frame"/>
      <geom name="obstacle_arm4" class="visual" type="capsule" size="0.003" fromto="0 0 0 0.0325 0.0325 0" material="obstacle_frame"/>
      <geom name="obstacle_motor1" class="visual" type="cylinder" size="0.004 0.005" pos="0.0325 -0.0325 0.002" material="motor"/>
      <geom name="obstacle_motor2" class="visual" type="cylinder" size="0.004 0.005" pos="-0.0325 -0.0325 0.002" material="motor"/>
      <geom name="obstacle_motor3" class="visual" type="cylinder" size="0.004 0.005" pos="-0.0325 0.0325 0.002" material="motor"/>
      <geom name="obstacle_motor4" class="visual" type="cylinder" size="0.004 0.005" pos="0.0325 0.0325 0.002" material="motor"/>
      <geom name="obstacle_prop1" class="visual" type="cylinder" size="0.0225 0.0008" pos="0.0325 -0.0325 0.008" material="prop"/>
      <geom name="obstacle_prop2" class="visual" type="cylinder" size="0.0225 0.0008" pos="-0.0325 -0.0325 0.008" material="prop"/>
      <geom name="obstacle_prop3" class="visual" type="cylinder" size="0.0225 0.0008" pos="-0.0325 0.0325 0.008" material="prop"/>
      <geom name="obstacle_prop4" class="visual" type="cylinder" size="0.0225 0.0008" pos="0.0325 0.0325 0.008" material="prop"/>
      <!-- Keep-out sphere of radius 3d (resized at load time). -->
      <geom name="obstacle_keepout" class="visual" type="sphere" size="0.138" rgba="0.85 0.25 0.15 0.12"/>
    </body>

    <!-- The target: a marker only, no collision. -->
    <body name="target" mocap="true" pos="1 1 1">
      <geom name="target_marker" class="visual" type="sphere" size="0.02" rgba="0.1 0.75 0.2 0.8"/>
      <geom name="target_zone" class="visual" type="sphere" size="0.05" rgba="0.1 0.75 0.2 0.15"/>
    </body>
  </worldbody>

  <actuator>
    <general name="rotor1" class="rotor" site="rotor1" gear="0 0 1 0 0 -0.0244"/>
    <general name="rotor2" class="rotor" site="rotor2" gear="0 0 1 0 0 0.0244"/>
    <general name="rotor3" class="rotor" site="rotor3" gear="0 0 1 0 0 -0.0244"/>
    <general name="rotor4" class="rotor" site="rotor4" gear="0 0 1 0 0 0.0244"/>
  </actuator>
</mujoco>
