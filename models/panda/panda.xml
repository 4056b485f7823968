<!--
  Franka Emika Panda (7 DoF, torque-controlled) written for forte_torch from published
  parameters. Every number and every approximation is sourced in README.md beside this file.

  Kinematics: Franka's modified (Craig) DH table; body i sits in link (i-1) at
  pos = (a, -sin(alpha) d, cos(alpha) d), quat = rotation alpha about x.
  Inertials: Gaz et al., RA-L 2019 (identified, physically feasible), in link frames.
  Fingers are rigidly held open; the end-effector site is the fingertip centre.
-->
<mujoco model="forte_panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="panda">
      <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
      <geom type="capsule" contype="1" conaffinity="0" condim="3" mass="0"
            friction="1 0.005 0.0001" rgba="0.92 0.92 0.94 1"/>
      <motor ctrllimited="true" gear="1"/>
      <default class="panda_dark">
        <geom rgba="0.22 0.22 0.25 1"/>
      </default>
      <default class="finger">
        <geom type="box" rgba="0.25 0.25 0.28 1" friction="1 0.005 0.0001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <geom name="link0_geom" type="cylinder" size="0.075 0.07" pos="-0.02 0 0.07" class="panda_dark"/>
      <body name="link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 0" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom name="link1_geom" fromto="0 0 -0.19 0 0 -0.03" size="0.062"/>
        <body name="link2" quat="0.70710678 -0.70710678 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom name="link2_geom_a" fromto="0 0 -0.06 0 0 0.06" size="0.062"/>
          <geom name="link2_geom_b" fromto="0 0 0 0 -0.2 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom name="link3_geom_a" fromto="0 0 -0.13 0 0 -0.02" size="0.058"/>
            <geom name="link3_geom_b" fromto="0 0 0 0.0825 0 0" size="0.056"/>
            <body name="link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom name="link4_geom_a" fromto="0 0 -0.055 0 0 0.055" size="0.058"/>
              <geom name="link4_geom_b" fromto="0 0 0 -0.0825 0.11 0" size="0.056" class="panda_dark"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom name="link5_geom_a" fromto="0 0 -0.27 0 0 -0.1" size="0.052"/>
                <geom name="link5_geom_b" fromto="0 0.075 -0.12 0 0.075 -0.03" size="0.035"/>
                <geom name="link5_geom_c" fromto="0 0 -0.04 0 0 0.03" size="0.055"/>
                <body name="link6" quat="0.70710678 0.70710678 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom name="link6_geom_a" fromto="0 0 -0.035 0 0 0.03" size="0.052" class="panda_dark"/>
                  <geom name="link6_geom_b" fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom name="link7_geom" fromto="0 0 -0.015 0 0 0.085" size="0.045" class="panda_dark"/>
                    <body name="hand" pos="0 0 0.107" quat="0.92387953 0 0 -0.38268343">
                      <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom name="hand_geom" type="box" size="0.028 0.1 0.029" pos="0 0 0.0294"/>
                      <geom name="hand_flange_geom" type="cylinder" size="0.045 0.006" pos="0 0 0.006" class="panda_dark"/>
                      <site name="ee_site" pos="0 0 0.1034" size="0.005" rgba="0.1 0.8 0.2 1"/>
                      <body name="left_finger" pos="0 0.025 0.0584">
                        <inertial pos="0 0 0.0225" mass="0.015" diaginertia="2.3e-6 2.3e-6 1e-6"/>
                        <geom name="left_finger_geom" class="finger" size="0.0105 0.0095 0.0225" pos="0 0 0.0225"/>
                      </body>
                      <body name="right_finger" pos="0 -0.025 0.0584">
                        <inertial pos="0 0 0.0225" mass="0.015" diaginertia="2.3e-6 2.3e-6 1e-6"/>
                        <geom name="right_finger_geom" class="finger" size="0.0105 0.0095 0.0225" pos="0 0 0.0225"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor1" joint="joint1" class="panda" ctrlrange="-87 87"/>
    <motor name="motor2" joint="joint2" class="panda" ctrlrange="-87 87"/>
    <motor name="motor3" joint="joint3" class="panda" ctrlrange="-87 87"/>
    <motor name="motor4" joint="joint4" class="panda" ctrlrange="-87 87"/>
    <motor name="motor5" joint="joint5" class="panda" ctrlrange="-12 12"/>
    <motor name="motor6" joint="joint6" class="panda" ctrlrange="-12 12"/>
    <motor name="motor7" joint="joint7" class="panda" ctrlrange="-12 12"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 -0.161 0 -2.4446 0 2.2268 0.78539816"/>
  </keyframe>
</mujoco>
