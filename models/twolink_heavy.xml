<!--
  HEAVY VARIANT of twolink.xml: the same geometry (link lengths, joints, motors),
  other dynamics, so one can show that the same learner adapts to another arm:
    forearm tube 0.25 -> 0.40 kg (+60 %), pen holder 0.05 kg -> a 0.20 kg tool
    at the tip, viscous damping 0.05 -> 0.08 (shoulder) and 0.03 -> 0.06 N m s/rad
    (elbow). Armature and motor limits unchanged (same motors).
  Measured (mj_fullM) at q2 = 0: M = [[0.1406, 0.0384], [0.0384, 0.0214]] kg m^2 (M12/M11 = 0.27).
  Everything below describes the light arm; the numbers in the XML are the heavy ones.

  fel_mj two-link planar arm: a desktop stand-in for the two-link manipulator of
  001 (Sugimoto, Alali, Hirata; Figs. 2, 3, 8) that writes one-stroke characters
  and draws ellipses.

  Frame: x to the right, y away from the writer, z up. The arm moves in the
  horizontal plane: both joints turn about +z and gravity points along -z, so
  gravity loads the bearings, never the joints (the joint torques see only
  inertia, Coriolis/centripetal terms, damping and the motors).

  Joint angles: q = (0, 0) is the arm stretched along +x; q1 (shoulder) is the
  upper-arm angle from +x, q2 (elbow) the forearm angle relative to the upper
  arm, both counter-clockwise seen from above. Link lengths are not hard-coded
  anywhere in Python: fel_mj.arm.model.ArmModel reads them from the joint
  anchors and the "pen" site below.

  Inertia: every geom carries an explicit `mass`; MuJoCo derives its centre of
  mass and inertia tensor from the geom's shape (inertiafromgeom, the default),
  so each body's inertia is that of its capsules and cylinders. The numbers are
  those of a light aluminium arm with geared DC motors:
    upper arm  0.25 m, tube 0.50 kg + elbow motor 0.35 kg at its far end
    forearm    0.22 m (elbow axis to pen tip), tube 0.25 kg + pen holder 0.05 kg
  The off-diagonal inertia M12 = I2 + m2 (lc2^2 + l1 lc2 cos q2) is then
  0.19 M11 and 0.51 sqrt(M11 M22) at q2 = 0 (mj_fullM, armature included:
  M = [[0.0873, 0.0162], [0.0162, 0.0116]] kg m^2): the joints are strongly
  coupled, which is what MIMO-FEL must learn (unlike Gymnasium's
  reacher, whose armature 1 and gear 200 make the arm nearly linear and
  decoupled).

  Numerics: 1 ms step (the 1 kHz control period) with the implicitfast
  integrator: it treats joint damping implicitly (unconditionally stable in the
  damping), costs one factorization of M per step like Euler, and is
  MuJoCo's recommended default; RK4 would cost four dynamics evaluations per
  step for no gain at this step size. No contacts: the arm never touches
  anything, so contacts are disabled and every geom has contype=conaffinity=0.
-->
<mujoco model="fel_mj_twolink_heavy">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <!-- Nothing collides: visual geometry only. -->
    <geom contype="0" conaffinity="0"/>
    <!-- Both joints turn about +z (the horizontal plane). -->
    <joint type="hinge" axis="0 0 1"/>
    <!-- Torque motors: gear 1, so ctrl is the joint torque [N m]. -->
    <motor gear="1" ctrllimited="true"/>
  </default>

  <visual>
    <global offwidth="1280" offheight="720"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.93 0.93 0.90" rgb2="0.88 0.88 0.85"
             width="256" height="256"/>
    <material name="paper" texture="grid" texrepeat="8 8" reflectance="0" specular="0" shininess="0"/>
    <material name="link" rgba="0.55 0.60 0.68 1"/>
    <material name="motor" rgba="0.20 0.22 0.25 1"/>
    <material name="pen" rgba="0.85 0.25 0.15 1"/>
  </asset>

  <worldbody>
    <light pos="0.3 -0.2 1.2" dir="-0.25 0.35 -1" diffuse="0.5 0.5 0.5"/>
    <!-- "top": the writer's view from above (x right, y up in the image). -->
    <camera name="top" pos="0 0.2 1.1" xyaxes="1 0 0 0 1 0" fovy="35"/>
    <!-- "perspective": from behind the writer, looking at the paper. -->
    <camera name="perspective" pos="0 -0.45 0.55" xyaxes="1 0 0 0 0.646 0.763" fovy="45"/>

    <!-- The writing plane, drawn for the viewer only (no collision): 0.5 m x
         0.4 m of paper (top at z = 3 mm) 5 mm below the pen tip (z = 8 mm), in front of the arm. -->
    <geom name="paper" type="box" pos="0 0.24 0.002" size="0.25 0.2 0.001" material="paper"/>

    <!-- Shoulder motor housing, fixed to the table (its mass loads nothing). -->
    <geom name="base" type="cylinder" pos="0 0 -0.005" size="0.035 0.03" material="motor"/>

    <body name="upper_arm" pos="0 0 0.04">
      <!-- armature: reflected rotor inertia of a geared motor (about 1e-6 kg m^2
           rotor x gear 100^2); damping: viscous loss of gear and bearings [N m s/rad].
           frictionloss (Coulomb friction [N m]) is 0: it lies outside the linear
           model class FEL learns; set 0.01-0.05 to test robustness to it
           (Menagerie's identified dynamixel_2r servo arm has 0.1). -->
      <joint name="shoulder" armature="0.01" damping="0.08" frictionloss="0"/>
      <geom name="upper_arm_tube" type="capsule" fromto="0 0 0 0.25 0 0" size="0.012"
            mass="0.5" material="link"/>
      <!-- Elbow motor stator, carried at the far end of the upper arm. -->
      <geom name="elbow_motor" type="cylinder" pos="0.25 0 0" size="0.022 0.025"
            mass="0.35" material="motor"/>

      <body name="forearm" pos="0.25 0 0">
        <!-- Elbow stops at +-170 deg (a real arm has them); references keep
             |sin q2| >= 0.25 (|q2| <= 165.5 deg), so the stops never act on them. -->
        <joint name="elbow" armature="0.005" damping="0.06" frictionloss="0"
               range="-2.97 2.97"/>
        <geom name="forearm_tube" type="capsule" fromto="0 0 0 0.22 0 0" size="0.01"
              mass="0.40" material="link"/>
        <!-- A heavy tool at the tip (0.20 kg); the pen points down at the paper. -->
        <geom name="pen_holder" type="cylinder" pos="0.22 0 -0.01" size="0.015 0.02"
              mass="0.20" material="pen"/>
        <site name="pen" pos="0.22 0 -0.032" size="0.004" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Motor limits: the default digits and ellipses need less than 60% of these
         (measured with ArmModel.inverse_dynamics along the reference). -->
    <motor name="shoulder_motor" joint="shoulder" ctrlrange="-3 3"/>
    <motor name="elbow_motor" joint="elbow" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
