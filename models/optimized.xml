<mujoco model="falcon_optimized">
  <compiler angle="radian" inertiafromgeom="false"/>

  <option timestep="0.001" integrator="implicitfast">
    <flag island="disable"/>
  </option>

  <size nkey="1"/>

  <worldbody>
    <geom name="base_plate" size="0.0904849 0.004" pos="0 0 -0.01" type="cylinder" contype="0" conaffinity="0" rgba="0.6 0.6 0.6 1"/>
    <geom size="0.01 0.012" pos="0.0250026 0.0998743 0" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="0.0739924 -0.07159 0" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="-0.0989949 -0.0282843 0" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <light pos="0 0 1"/>
    <body name="crank1" pos="0.0250026 0.0998743 0">
      <inertial pos="-0.0125743 0.0469278 0.0503951" quat="0.926755 -0.364681 -0.0839201 0.0330228" mass="0.06" diaginertia="9.8135e-05 9.8135e-05 2.7e-07"/>
      <joint name="theta1_1" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.74533" ref="0.803702" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="0.965926 0.258819 0"/>
      <geom size="0.006 0.07" pos="-0.0125743 0.0469278 0.0503951" quat="0.374212 0.895745 0.240014 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee1" pos="-0.0251485 0.0938556 0.10079">
        <inertial pos="0.00672079 -0.0250823 0.0150236" quat="0.864467 0.489885 0.0980781 0.0555799" mass="0.01" diaginertia="3.5625e-06 3.5625e-06 1.125e-06"/>
        <joint name="knee_1" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.261799 2.61609" ref="1.81338" axis="0.965926 0.258819 0"/>
        <geom size="0.005 0.03" pos="0.00672079 -0.0250823 0.0150236" quat="0.499607 -0.836736 -0.224203 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.03" pos="0.0134416 -0.0501646 0.0300472" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod1a" pos="-0.0155362 -0.0579292 0.0300472">
          <inertial pos="0.00335571 -0.06082 0.0344916" quat="0.863842 0.503192 0.0207176 0.0120681" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_1a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.523599 2.61799" ref="1.39126" axis="-0.129613 0.483722 0.865571"/>
          <geom name="rod1a_geom" size="0.003 0.07" pos="0.00335571 -0.06082 0.0344916" quat="0.503618 -0.862614 -0.0475943 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1a_end" size="0.002" pos="0.00671142 -0.12164 0.0689832"/>
        </body>
        <body name="rod1b" pos="0.0424194 -0.0424001 0.0300472">
          <inertial pos="0.00335571 -0.06082 0.0344916" quat="0.863842 0.503192 0.0207176 0.0120681" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_1b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.39126" axis="-0.129613 0.483722 0.865571" limited="false"/>
          <geom name="rod1b_geom" size="0.003 0.07" pos="0.00335571 -0.06082 0.0344916" quat="0.503618 -0.862614 -0.0475943 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1b_end" size="0.002" pos="0.00671142 -0.12164 0.0689832"/>
        </body>
      </body>
    </body>
    <body name="crank2" pos="0.0739924 -0.07159 0">
      <inertial pos="0.0469278 -0.0125743 0.0503951" quat="0.926755 0.0839201 0.364681 -0.0330228" mass="0.06" diaginertia="9.8135e-05 9.8135e-05 2.7e-07"/>
      <joint name="theta1_2" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.74533" ref="0.803702" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.258819 -0.965926 0"/>
      <geom size="0.006 0.07" pos="0.0469278 -0.0125743 0.0503951" quat="0.374212 -0.240014 -0.895745 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee2" pos="0.0938556 -0.0251485 0.10079">
        <inertial pos="-0.0250823 0.00672079 0.0150236" quat="0.415753 0.650572 0.57197 0.277049" mass="0.01" diaginertia="3.5625e-06 3.5625e-06 1.125e-06"/>
        <joint name="knee_2" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.261799 2.61609" ref="1.81338" axis="-0.258819 -0.965926 0"/>
        <geom size="0.005 0.03" pos="-0.0250823 0.00672079 0.0150236" quat="0.499607 0.224203 0.836736 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.03" pos="-0.0501646 0.0134416 0.0300472" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod2a" pos="-0.0424001 0.0424194 0.0300472">
          <inertial pos="-0.0543495 0.0275039 0.0344916" quat="0.457987 0.675367 0.538747 0.209474" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_2a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.523599 2.61799" ref="1.39126" axis="0.483722 -0.129613 0.865571"/>
          <geom name="rod2a_geom" size="0.003 0.07" pos="-0.0543495 0.0275039 0.0344916" quat="0.503618 0.390089 0.770843 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2a_end" size="0.002" pos="-0.108699 0.0550077 0.0689832"/>
        </body>
        <body name="rod2b" pos="-0.0579292 -0.0155362 0.0300472">
          <inertial pos="-0.0543495 0.0275039 0.0344916" quat="0.457987 0.675367 0.538747 0.209474" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_2b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.39126" axis="0.483722 -0.129613 0.865571" limited="false"/>
          <geom name="rod2b_geom" size="0.003 0.07" pos="-0.0543495 0.0275039 0.0344916" quat="0.503618 0.390089 0.770843 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2b_end" size="0.002" pos="-0.108699 0.0550077 0.0689832"/>
        </body>
      </body>
    </body>
    <body name="crank3" pos="-0.0989949 -0.0282843 0">
      <inertial pos="-0.0343535 -0.0343535 0.0503951" quat="0.924324 0.28508 -0.242413 -0.0747651" mass="0.06" diaginertia="9.8135e-05 9.8135e-05 2.7e-07"/>
      <joint name="theta1_3" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.74533" ref="0.803702" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.707107 0.707107 0"/>
      <geom size="0.006 0.07" pos="-0.0343535 -0.0343535 0.0503951" quat="0.374212 -0.655731 0.655731 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee3" pos="-0.0687071 -0.0687071 0.10079">
        <inertial pos="0.0183615 0.0183615 0.0150236" quat="0.461576 0.800313 -0.3315 -0.191191" mass="0.01" diaginertia="3.5625e-06 3.5625e-06 1.125e-06"/>
        <joint name="knee_3" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.261799 2.61609" ref="1.81338" axis="-0.707107 0.707107 0"/>
        <geom size="0.005 0.03" pos="0.0183615 0.0183615 0.0150236" quat="0.499607 0.612533 -0.612533 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.03" pos="0.0367231 0.0367231 0.0300472" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod3a" pos="0.0579363 0.0155099 0.0300472">
          <inertial pos="0.0509938 0.0333161 0.0344916" quat="0.524048 0.1681 0.474735 0.686835" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_3a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.523599 2.61799" ref="1.39126" axis="-0.354109 -0.354109 0.865571"/>
          <geom name="rod3a_geom" size="0.003 0.07" pos="0.0509938 0.0333161 0.0344916" quat="0.503618 0.472525 -0.723249 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3a_end" size="0.002" pos="0.101988 0.0666322 0.0689832"/>
        </body>
        <body name="rod3b" pos="0.0155099 0.0579363 0.0300472">
          <inertial pos="0.0509938 0.0333161 0.0344916" quat="0.524048 0.1681 0.474735 0.686835" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_3b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.39126" axis="-0.354109 -0.354109 0.865571" limited="false"/>
          <geom name="rod3b_geom" size="0.003 0.07" pos="0.0509938 0.0333161 0.0344916" quat="0.503618 0.472525 -0.723249 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3b_end" size="0.002" pos="0.101988 0.0666322 0.0689832"/>
        </body>
      </body>
    </body>
    <body name="platform" pos="0 0 0.199821">
      <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.1" diaginertia="1.28e-05 6.4e-06 6.4e-06"/>
      <joint name="platform_free" type="free"/>
      <geom name="platform_disc" size="0.016 0.003" type="cylinder" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0148408" pos="0.0100035 0.0109626 0" quat="0.707107 0.522327 -0.476628 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.03" pos="0.020007 0.0219253 0" quat="0.707107 0.183013 -0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0148408" pos="0.00449217 -0.0141446 0" quat="0.707107 -0.673936 -0.214034 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.03" pos="0.00898434 -0.0282893 0" quat="0.707107 -0.683013 0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0148408" pos="-0.0144957 0.00318198 0" quat="0.707107 0.151609 0.690663 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.03" pos="-0.0289914 0.00636396 0" quat="0.707107 0.5 0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <site name="platform_ball1a" size="0.002" pos="-0.00897073 0.0141607 0"/>
      <site name="platform_ball1b" size="0.002" pos="0.0489848 0.0296899 0"/>
      <site name="platform_ball2a" size="0.002" pos="0.0167489 0.000688524 0"/>
      <site name="platform_ball2b" size="0.002" pos="0.00121977 -0.057267 0"/>
      <site name="platform_ball3a" size="0.002" pos="-0.00777817 -0.0148492 0"/>
      <site name="platform_ball3b" size="0.002" pos="-0.0502046 0.0275772 0"/>
    </body>
  </worldbody>

  <contact>
    <pair geom1="base_plate" geom2="rod1a_geom" condim="1" solref="0.002" solimp="0.99 0.9999"/>
    <pair geom1="base_plate" geom2="platform_disc" condim="1" solref="0.002" solimp="0.99 0.9999"/>
    <pair geom1="base_plate" geom2="rod2a_geom" condim="1" solref="0.002" solimp="0.99 0.9999"/>
    <pair geom1="base_plate" geom2="rod3a_geom" condim="1" solref="0.002" solimp="0.99 0.9999"/>
  </contact>

  <equality>
    <connect name="loop1a" site1="rod1a_end" site2="platform_ball1a" solref="0.002 0.5" solimp="0.9999 0.9999"/>
    <connect name="loop1b" site1="rod1b_end" site2="platform_ball1b" solref="0.002 0.5" solimp="0.9999 0.9999"/>
    <connect name="loop2a" site1="rod2a_end" site2="platform_ball2a" solref="0.002 0.5" solimp="0.9999 0.9999"/>
    <connect name="loop2b" site1="rod2b_end" site2="platform_ball2b" solref="0.002 0.5" solimp="0.9999 0.9999"/>
    <connect name="loop3a" site1="rod3a_end" site2="platform_ball3a" solref="0.002 0.5" solimp="0.9999 0.9999"/>
    <connect name="loop3b" site1="rod3b_end" site2="platform_ball3b" solref="0.002 0.5" solimp="0.9999 0.9999"/>
  </equality>

  <actuator>
    <general name="motor1" joint="theta1_1" ctrlrange="-1 1" forcerange="-0.06 0.06" gear="7.7193" biastype="affine" gainprm="0.1125" biasprm="0 0 -0.0001125"/>
    <general name="motor2" joint="theta1_2" ctrlrange="-1 1" forcerange="-0.06 0.06" gear="7.7193" biastype="affine" gainprm="0.1125" biasprm="0 0 -0.0001125"/>
    <general name="motor3" joint="theta1_3" ctrlrange="-1 1" forcerange="-0.06 0.06" gear="7.7193" biastype="affine" gainprm="0.1125" biasprm="0 0 -0.0001125"/>
  </actuator>

  <keyframe>
    <key name="home"/>
  </keyframe>
</mujoco>
