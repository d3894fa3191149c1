<mujoco model="falcon_original">
  <compiler angle="radian" inertiafromgeom="false"/>

  <option timestep="0.001" integrator="implicitfast">
    <flag island="disable"/>
  </option>

  <size nkey="1"/>

  <worldbody>
    <geom name="base_plate" size="0.0517114 0.004" pos="0 0 -0.01" type="cylinder" contype="0" conaffinity="0" rgba="0.6 0.6 0.6 1"/>
    <geom size="0.01 0.012" pos="0.01264 0.0416921 0" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="0.0297864 -0.0317926 0" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="-0.0424264 -0.00989949 0" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <light pos="0 0 1"/>
    <body name="crank1" pos="0.01264 0.0416921 0">
      <inertial pos="-0.00709234 0.026469 0.0122103" quat="0.5352 0.836294 0.0641732 0.100276" mass="0.03" diaginertia="9.0675e-06 9.0675e-06 1.35e-07"/>
      <joint name="theta1_1" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.48975" ref="0.41918" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="0.965926 0.258819 0"/>
      <geom size="0.006 0.03" pos="-0.00709234 0.026469 0.0122103" quat="0.544513 0.810173 0.217085 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee1" pos="-0.0141847 0.0529379 0.0244207">
        <inertial pos="0.00185413 -0.00691971 0.00962704" quat="0.94898 0.305669 0.0737567 0.0237572" mass="0.005" diaginertia="2.85e-07 2.85e-07 9e-08"/>
        <joint name="knee_1" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.274416 2.96706" ref="1.79135" axis="0.965926 0.258819 0"/>
        <geom size="0.005 0.012" pos="0.00185413 -0.00691971 0.00962704" quat="0.314441 -0.916931 -0.245691 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.012" pos="0.00370826 -0.0138394 0.0192541" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod1a" pos="-0.00788285 -0.0169452 0.0192541">
          <inertial pos="0.00892173 -0.0294327 0.0413082" quat="0.948867 0.303464 0.0828158 0.0264859" mass="0.01" diaginertia="8.86333e-06 8.86333e-06 4.5e-08"/>
          <joint name="theta3_1a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.536074 2.59148" ref="1.59022" axis="-0.207638 0.774917 0.596984"/>
          <geom name="rod1a_geom" size="0.003 0.0515" pos="0.00892173 -0.0294327 0.0413082" quat="0.314562 -0.908419 -0.275363 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1a_end" size="0.002" pos="0.0178435 -0.0588653 0.0826165"/>
        </body>
        <body name="rod1b" pos="0.0152994 -0.0107336 0.0192541">
          <inertial pos="0.00892173 -0.0294327 0.0413082" quat="0.948867 0.303464 0.0828158 0.0264859" mass="0.01" diaginertia="8.86333e-06 8.86333e-06 4.5e-08"/>
          <joint name="theta3_1b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.59022" axis="-0.207638 0.774917 0.596984" limited="false"/>
          <geom name="rod1b_geom" size="0.003 0.0515" pos="0.00892173 -0.0294327 0.0413082" quat="0.314562 -0.908419 -0.275363 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1b_end" size="0.002" pos="0.0178435 -0.0588653 0.0826165"/>
        </body>
      </body>
    </body>
    <body name="crank2" pos="0.0297864 -0.0317926 0">
      <inertial pos="0.026469 -0.00709234 0.0122103" quat="0.636726 0.449349 0.307538 0.545972" mass="0.03" diaginertia="9.0675e-06 9.0675e-06 1.35e-07"/>
      <joint name="theta1_2" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.48975" ref="0.41918" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.258819 -0.965926 0"/>
      <geom size="0.006 0.03" pos="0.026469 -0.00709234 0.0122103" quat="0.544513 -0.217085 -0.810173 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee2" pos="0.0529379 -0.0141847 0.0244207">
        <inertial pos="-0.00691971 0.00185413 0.00962704" quat="0.94898 -0.0737567 -0.305669 -0.0237572" mass="0.005" diaginertia="2.85e-07 2.85e-07 9e-08"/>
        <joint name="knee_2" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.274416 2.96706" ref="1.79135" axis="-0.258819 -0.965926 0"/>
        <geom size="0.005 0.012" pos="-0.00691971 0.00185413 0.00962704" quat="0.314441 0.245691 0.916931 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.012" pos="-0.0138394 0.00370826 0.0192541" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod2a" pos="-0.0107336 0.0152994 0.0192541">
          <inertial pos="-0.0299503 0.00698988 0.0413082" quat="0.949005 -0.0647016 -0.307836 -0.0209877" mass="0.01" diaginertia="8.86333e-06 8.86333e-06 4.5e-08"/>
          <joint name="theta3_2a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.536074 2.59148" ref="1.59022" axis="0.774917 -0.207638 0.596984"/>
          <geom name="rod2a_geom" size="0.003 0.0515" pos="-0.0299503 0.00698988 0.0413082" quat="0.314562 0.215738 0.924396 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2a_end" size="0.002" pos="-0.0599006 0.0139798 0.0826165"/>
        </body>
        <body name="rod2b" pos="-0.0169452 -0.00788285 0.0192541">
          <inertial pos="-0.0299503 0.00698988 0.0413082" quat="0.949005 -0.0647016 -0.307836 -0.0209877" mass="0.01" diaginertia="8.86333e-06 8.86333e-06 4.5e-08"/>
          <joint name="theta3_2b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.59022" axis="0.774917 -0.207638 0.596984" limited="false"/>
          <geom name="rod2b_geom" size="0.003 0.0515" pos="-0.0299503 0.00698988 0.0413082" quat="0.314562 0.215738 0.924396 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2b_end" size="0.002" pos="-0.0599006 0.0139798 0.0826165"/>
        </body>
      </body>
    </body>
    <body name="crank3" pos="-0.0424264 -0.00989949 0">
      <inertial pos="-0.0193766 -0.0193766 0.0122103" quat="0.774906 0.503064 -0.208376 -0.320977" mass="0.03" diaginertia="9.0675e-06 9.0675e-06 1.35e-07"/>
      <joint name="theta1_3" solreflimit="0.002" solimplimit="0.99 0.9999" range="-0.785398 1.48975" ref="0.41918" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.707107 0.707107 0"/>
      <geom size="0.006 0.03" pos="-0.0193766 -0.0193766 0.0122103" quat="0.544513 -0.593088 0.593088 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee3" pos="-0.0387533 -0.0387533 0.0244207">
        <inertial pos="0.00506558 0.00506558 0.00962704" quat="0.94786 -0.234155 0.209869 -0.051845" mass="0.005" diaginertia="2.85e-07 2.85e-07 9e-08"/>
        <joint name="knee_3" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.274416 2.96706" ref="1.79135" axis="-0.707107 0.707107 0"/>
        <geom size="0.005 0.012" pos="0.00506558 0.00506558 0.00962704" quat="0.314441 0.67124 -0.67124 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.012" pos="0.0101312 0.0101312 0.0192541" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod3a" pos="0.0186164 0.00164587 0.0192541">
          <inertial pos="0.0210286 0.0224428 0.0413082" quat="0.947844 -0.240856 0.20233 -0.051414" mass="0.01" diaginertia="8.86333e-06 8.86333e-06 4.5e-08"/>
          <joint name="theta3_3a" solreflimit="0.002" solimplimit="0.99 0.9999" range="0.536074 2.59148" ref="1.59022" axis="-0.567279 -0.567279 0.596984"/>
          <geom name="rod3a_geom" size="0.003 0.0515" pos="0.0210286 0.0224428 0.0413082" quat="0.314562 0.692681 -0.649033 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3a_end" size="0.002" pos="0.0420571 0.0448856 0.0826165"/>
        </body>
        <body name="rod3b" pos="0.00164587 0.0186164 0.0192541">
          <inertial pos="0.0210286 0.0224428 0.0413082" quat="0.947844 -0.240856 0.20233 -0.051414" mass="0.01" diaginertia="8.86333e-06 8.86333e-06 4.5e-08"/>
          <joint name="theta3_3b" solreflimit="0.002" solimplimit="0.99 0.9999" ref="1.59022" axis="-0.567279 -0.567279 0.596984" limited="false"/>
          <geom name="rod3b_geom" size="0.003 0.0515" pos="0.0210286 0.0224428 0.0413082" quat="0.314562 0.692681 -0.649033 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3b_end" size="0.002" pos="0.0420571 0.0448856 0.0826165"/>
        </body>
      </body>
    </body>
    <body name="platform" pos="0 0 0.126291">
      <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.1" diaginertia="1.28e-05 6.4e-06 6.4e-06"/>
      <joint name="platform_free" type="free"/>
      <geom name="platform_disc" size="0.016 0.003" type="cylinder" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0148408" pos="0.0100035 0.0109626 0" quat="0.707107 0.522327 -0.476628 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.012" pos="0.020007 0.0219253 0" quat="0.707107 0.183013 -0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0148408" pos="0.00449217 -0.0141446 0" quat="0.707107 -0.673936 -0.214034 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.012" pos="0.00898434 -0.0282893 0" quat="0.707107 -0.683013 0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.0148408" pos="-0.0144957 0.00318198 0" quat="0.707107 0.151609 0.690663 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <geom size="0.003 0.012" pos="-0.0289914 0.00636396 0" quat="0.707107 0.5 0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
      <site name="platform_ball1a" size="0.002" pos="0.00841593 0.0188195 0"/>
      <site name="platform_ball1b" size="0.002" pos="0.0315982 0.0250311 0"/>
      <site name="platform_ball2a" size="0.002" pos="0.0120902 -0.0166981 0"/>
      <site name="platform_ball2b" size="0.002" pos="0.00587851 -0.0398804 0"/>
      <site name="platform_ball3a" size="0.002" pos="-0.0205061 -0.00212132 0"/>
      <site name="platform_ball3b" size="0.002" pos="-0.0374767 0.0148492 0"/>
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
