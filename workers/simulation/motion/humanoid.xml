<!--
  choreograph's humanoid: DeepMimic's skeleton (its humanoid3d character: link offsets, shapes and
  masses, 45 kg in all), Z-up. DeepMimic's Y-up frame maps to this one by (x, y, z) -> (x, -z, y), a
  rotation of +90 degrees about x, so its forward axis stays +x and its right side (+z) becomes -y.
  Joints carry DeepMimic's names; knees and elbows bend about DeepMimic's z, here -y. Actuators are
  not declared here: choreograph adds position (PD) actuators for the joints it drives, with each
  joint's gains (workers/motion/character.py).
-->
<mujoco model="choreograph-humanoid">
  <compiler angle="radian"/>
  <option timestep="0.004166666666666667" integrator="implicitfast"/>
  <default>
    <joint armature="0.01" damping="0"/>
    <geom contype="2" conaffinity="1" friction="0.9 0.005 0.0001" rgba="0.82 0.62 0.45 1"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="2" rgba="0.55 0.6 0.65 1"/>
    <body name="pelvis" pos="0 0 0.9">
      <freejoint name="root"/>
      <geom name="pelvis" type="sphere" size="0.09" pos="0 0 0.07" mass="6"/>
      <body name="torso" pos="0 0 0.236151">
        <joint name="chest" type="ball"/>
        <geom name="torso" type="sphere" size="0.11" pos="0 0 0.12" mass="14"/>
        <body name="head" pos="0 0 0.223894">
          <joint name="neck" type="ball"/>
          <geom name="head" type="sphere" size="0.1025" pos="0 0 0.175" mass="2"/>
        </body>
        <body name="right_upper_arm" pos="-0.02405 -0.18311 0.2435">
          <joint name="right_shoulder" type="ball"/>
          <geom name="right_upper_arm" type="capsule" fromto="0 0 -0.05 0 0 -0.23" size="0.045" mass="1.5"/>
          <body name="right_forearm" pos="0 0 -0.274788">
            <joint name="right_elbow" type="hinge" axis="0 -1 0"/>
            <geom name="right_forearm" type="capsule" fromto="0 0 -0.0525 0 0 -0.1875" size="0.04" mass="1"/>
            <body name="right_hand" pos="0 0 -0.258947">
              <geom name="right_hand" type="sphere" size="0.04" mass="0.5"/>
            </body>
          </body>
        </body>
        <body name="left_upper_arm" pos="-0.02405 0.18311 0.2435">
          <joint name="left_shoulder" type="ball"/>
          <geom name="left_upper_arm" type="capsule" fromto="0 0 -0.05 0 0 -0.23" size="0.045" mass="1.5"/>
          <body name="left_forearm" pos="0 0 -0.274788">
            <joint name="left_elbow" type="hinge" axis="0 -1 0"/>
            <geom name="left_forearm" type="capsule" fromto="0 0 -0.0525 0 0 -0.1875" size="0.04" mass="1"/>
            <body name="left_hand" pos="0 0 -0.258947">
              <geom name="left_hand" type="sphere" size="0.04" mass="0.5"/>
            </body>
          </body>
        </body>
      </body>
      <body name="right_thigh" pos="0 -0.084887 0">
        <joint name="right_hip" type="ball"/>
        <geom name="right_thigh" type="capsule" fromto="0 0 -0.06 0 0 -0.36" size="0.055" mass="4.5"/>
        <body name="right_shin" pos="0 0 -0.421546">
          <joint name="right_knee" type="hinge" axis="0 -1 0"/>
          <geom name="right_shin" type="capsule" fromto="0 0 -0.045 0 0 -0.355" size="0.05" mass="3"/>
          <body name="right_foot" pos="0 0 -0.40987">
            <joint name="right_ankle" type="ball"/>
            <geom name="right_foot" type="box" size="0.0885 0.045 0.0275" pos="0.045 0 -0.0225" mass="1"/>
          </body>
        </body>
      </body>
      <body name="left_thigh" pos="0 0.084887 0">
        <joint name="left_hip" type="ball"/>
        <geom name="left_thigh" type="capsule" fromto="0 0 -0.06 0 0 -0.36" size="0.055" mass="4.5"/>
        <body name="left_shin" pos="0 0 -0.421546">
          <joint name="left_knee" type="hinge" axis="0 -1 0"/>
          <geom name="left_shin" type="capsule" fromto="0 0 -0.045 0 0 -0.355" size="0.05" mass="3"/>
          <body name="left_foot" pos="0 0 -0.40987">
            <joint name="left_ankle" type="ball"/>
            <geom name="left_foot" type="box" size="0.0885 0.045 0.0275" pos="0.045 0 -0.0225" mass="1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
