<mujoco model="falcon_novint">
  <compiler angle="radian" inertiafromgeom="false"/>

  <option timestep="0.001" integrator="implicitfast">
    <flag island="disable"/>
  </option>

  <size nkey="1"/>

  <worldbody>
    <geom name="base_plate" size="0.0519191 0.004" pos="0 0 -0.01" type="cylinder" contype="0" conaffinity="0" rgba="0.6 0.6 0.6 1"/>
    <geom size="0.01 0.012" pos="0.0119505 0.0446132 0" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="0.0326609 -0.032656 0" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="-0.0446114 -0.0119572 0" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <light pos="0 0 1"/>
    <body name="crank1" pos="0.0119505 0.0446132 0">
      <inertial pos="-0.00700445 0.026141 0.0129455" quat="0.523703 0.843751 0.0619943 0.0998805" mass="0.03" diaginertia="9.0675e-06 9.0675e-06 1.35e-07"/>
      <joint name="theta1_1" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.59607" ref="0.446175" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="0.965926 0.258819 0"/>
      <geom size="0.006 0.03" pos="-0.00700445 0.026141 0.0129455" quat="0.533143 0.817198 0.218967 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee1" pos="-0.0140089 0.052282 0.0258911">
        <inertial pos="0.00185669 -0.00692925 0.00866607" quat="0.94043 0.329751 0.0781394 0.0273987" mass="0.005" diaginertia="2.50488e-07 2.50488e-07 7.91016e-08"/>
        <joint name="knee_1" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.261799 2.96706" ref="1.81608" axis="0.965926 0.258819 0"/>
        <geom size="0.005 0.01125" pos="0.00185669 -0.00692925 0.00866607" quat="0.338883 -0.908771 -0.243504 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.01125" pos="0.00371337 -0.0138585 0.0173321" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod1a" pos="-0.00715329 -0.0167702 0.0173321">
          <inertial pos="0.00937923 -0.0313139 0.0394719" quat="0.940307 0.327686 0.0867752 0.0302402" mass="0.01" diaginertia="8.77771e-06 8.77771e-06 4.5e-08"/>
          <joint name="theta3_1a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.523599 2.60637" ref="1.58943" axis="-0.199373 0.744069 0.637661"/>
          <geom name="rod1a_geom" size="0.003 0.05125" pos="0.00937923 -0.0313139 0.0394719" quat="0.338981 -0.901235 -0.26994 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1a_end" size="0.002" pos="0.0187585 -0.0626278 0.0789438"/>
        </body>
        <body name="rod1b" pos="0.01458 -0.0109468 0.0173321">
          <inertial pos="0.00937923 -0.0313139 0.0394719" quat="0.940307 0.327686 0.0867752 0.0302402" mass="0.01" diaginertia="8.77771e-06 8.77771e-06 4.5e-08"/>
          <joint name="theta3_1b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.58943" axis="-0.199373 0.744069 0.637661" limited="false"/>
          <geom name="rod1b_geom" size="0.003 0.05125" pos="0.00937923 -0.0313139 0.0394719" quat="0.338981 -0.901235 -0.26994 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1b_end" size="0.002" pos="0.0187585 -0.0626278 0.0789438"/>
        </body>
      </body>
    </body>
    <body name="crank2" pos="0.0326609 -0.032656 0">
      <inertial pos="0.026141 -0.00700445 0.0129455" quat="0.640459 0.44094 0.299688 0.552785" mass="0.03" diaginertia="9.0675e-06 9.0675e-06 1.35e-07"/>
      <joint name="theta1_2" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.59607" ref="0.446175" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.258819 -0.965926 0"/>
      <geom size="0.006 0.03" pos="0.026141 -0.00700445 0.0129455" quat="0.533143 -0.218967 -0.817198 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee2" pos="0.052282 -0.0140089 0.0258911">
        <inertial pos="-0.00692925 0.00185669 0.00866607" quat="0.94043 -0.0781394 -0.329751 -0.0273987" mass="0.005" diaginertia="2.50488e-07 2.50488e-07 7.91016e-08"/>
        <joint name="knee_2" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.261799 2.96706" ref="1.81608" axis="-0.258819 -0.965926 0"/>
        <geom size="0.005 0.01125" pos="-0.00692925 0.00185669 0.00866607" quat="0.338883 0.243504 0.908771 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.01125" pos="-0.0138585 0.00371337 0.0173321" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod2a" pos="-0.0109468 0.01458 0.0173321">
          <inertial pos="-0.0318083 0.00753431 0.0394719" quat="0.940474 -0.0695075 -0.331779 -0.0245207" mass="0.01" diaginertia="8.77771e-06 8.77771e-06 4.5e-08"/>
          <joint name="theta3_2a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.523599 2.60637" ref="1.58943" axis="0.744069 -0.199373 0.637661"/>
          <geom name="rod2a_geom" size="0.003 0.05125" pos="-0.0318083 0.00753431 0.0394719" quat="0.338981 0.216842 0.915462 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2a_end" size="0.002" pos="-0.0636165 0.0150686 0.0789438"/>
        </body>
        <body name="rod2b" pos="-0.0167702 -0.00715329 0.0173321">
          <inertial pos="-0.0318083 0.00753431 0.0394719" quat="0.940474 -0.0695075 -0.331779 -0.0245207" mass="0.01" diaginertia="8.77771e-06 8.77771e-06 4.5e-08"/>
          <joint name="theta3_2b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.58943" axis="0.744069 -0.199373 0.637661" limited="false"/>
          <geom name="rod2b_geom" size="0.003 0.05125" pos="-0.0318083 0.00753431 0.0394719" quat="0.338981 0.216842 0.915462 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2b_end" size="0.002" pos="-0.0636165 0.0150686 0.0789438"/>
        </body>
      </body>
    </body>
    <body name="crank3" pos="-0.0446114 -0.0119572 0">
      <inertial pos="-0.0191365 -0.0191365 0.0129455" quat="0.781625 0.49256 -0.204025 -0.32376" mass="0.03" diaginertia="9.0675e-06 9.0675e-06 1.35e-07"/>
      <joint name="theta1_3" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.59607" ref="0.446175" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.707107 0.707107 0"/>
      <geom size="0.006 0.03" pos="-0.0191365 -0.0191365 0.0129455" quat="0.533143 -0.59823 0.59823 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee3" pos="-0.0382731 -0.0382731 0.0258911">
        <inertial pos="0.00507256 0.00507256 0.00866607" quat="0.938872 -0.254575 0.22368 -0.0606509" mass="0.005" diaginertia="2.50488e-07 2.50488e-07 7.91016e-08"/>
        <joint name="knee_3" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.261799 2.96706" ref="1.81608" axis="-0.707107 0.707107 0"/>
        <geom size="0.005 0.01125" pos="0.00507256 0.00507256 0.00866607" quat="0.338883 0.665266 -0.665266 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.01125" pos="0.0101451 0.0101451 0.0173321" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod3a" pos="0.0181001 0.00219017 0.0173321">
          <inertial pos="0.022429 0.0237796 0.0394719" quat="0.938869 -0.260959 0.216353 -0.0601354" mass="0.01" diaginertia="8.77771e-06 8.77771e-06 4.5e-08"/>
          <joint name="theta3_3a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.523599 2.60637" ref="1.58943" axis="-0.544696 -0.544696 0.637661"/>
          <geom name="rod3a_geom" size="0.003 0.05125" pos="0.022429 0.0237796 0.0394719" quat="0.338981 0.684392 -0.645522 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3a_end" size="0.002" pos="0.0448581 0.0475592 0.0789438"/>
        </body>
        <body name="rod3b" pos="0.00219017 0.0181001 0.0173321">
          <inertial pos="0.022429 0.0237796 0.0394719" quat="0.938869 -0.260959 0.216353 -0.0601354" mass="0.01" diaginertia="8.77771e-06 8.77771e-06 4.5e-08"/>
          <joint name="theta3_3b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.58943" axis="-0.544696 -0.544696 0.637661" limited="false"/>
          <geom name="rod3b_geom" size="0.003 0.05125" pos="0.022429 0.0237796 0.0394719" quat="0.338981 0.684392 -0.645522 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3b_end" size="0.002" pos="0.0448581 0.0475592 0.0789438"/>
        </body>
      </body>
    </body>
    <body name="platform" pos="0 0 0.122167">
      <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.1" diaginertia="1.04112e-05 5.20562e-06 5.20562e-06"/>
      <joint name="platform_free" type="free"/>
      <geom name="platform_disc" size="0.01443 0.003" type="cylinder" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0144328" pos="0.0102067 0.0102044 0" quat="0.707107 0.499944 -0.500056 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.01125" pos="0.0204134 0.0204088 0" quat="0.707107 0.183013 -0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0144328" pos="0.00373392 -0.0139415 0" quat="0.707107 -0.683033 -0.182936 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.01125" pos="0.00746783 -0.0278829 0" quat="0.707107 -0.683013 0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0144328" pos="-0.0139406 0.00373706 0" quat="0.707107 0.18309 0.682992 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.01125" pos="-0.0278812 0.00747412 0" quat="0.707107 0.5 0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <site name="platform_ball1a" size="0.002" pos="0.00954672 0.0174971 0"/>
      <site name="platform_ball1b" size="0.002" pos="0.0312801 0.0233205 0"/>
      <site name="platform_ball2a" size="0.002" pos="0.0103795 -0.0170162 0"/>
      <site name="platform_ball2b" size="0.002" pos="0.00455612 -0.0387496 0"/>
      <site name="platform_ball3a" size="0.002" pos="-0.0199263 -0.000480833 0"/>
      <site name="platform_ball3b" size="0.002" pos="-0.0358362 0.0154291 0"/>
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
