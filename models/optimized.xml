<mujoco model="falcon_optimized">
  <compiler angle="radian" inertiafromgeom="false"/>

  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable" island="disable"/>
  </option>

  <size nkey="1"/>

  <worldbody>
    <geom size="0.11 0.004" pos="0 0 -0.01" type="cylinder" contype="0" conaffinity="0" rgba="0.6 0.6 0.6 1"/>
    <geom size="0.01 0.012" pos="0.0250026 0.0998743 0" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="0.0739924 -0.07159 0" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <geom size="0.01 0.012" pos="-0.0989949 -0.0282843 0" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
    <light pos="0 0 1"/>
    <body name="crank1" pos="0.0250026 0.0998743 0">
      <inertial pos="-0.0126554 0.0472306 0.050091" quat="0.925565 -0.367546 -0.0843622 0.0335006" mass="0.06" diaginertia="9.8135e-05 9.8135e-05 2.7e-07"/>
      <joint name="theta1_1" range="-0.785398 1.74533" ref="0.797463" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="0.965926 0.258819 0"/>
      <geom size="0.006 0.07" pos="-0.0126554 0.0472306 0.050091" quat="0.377103 0.894613 0.239711 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee1" pos="-0.0253108 0.0944612 0.100182">
        <inertial pos="0.0067454 -0.0251742 0.014858" quat="0.862836 0.492658 0.0982609 0.0561046" mass="0.01" diaginertia="3.5625e-06 3.5625e-06 1.125e-06"/>
        <joint name="knee_1" range="0.261799 2.96706" ref="1.82599" axis="0.965926 0.258819 0"/>
        <geom size="0.005 0.03" pos="0.0067454 -0.0251742 0.014858" quat="0.502361 -0.835195 -0.22379 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.03" pos="0.0134908 -0.0503484 0.029716" quat="0.707107 -0.183013 0.683013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod1a" pos="-0.015487 -0.0581129 0.029716">
          <inertial pos="0.00341222 -0.0610309 0.0341114" quat="0.862265 0.50587 0.0210285 0.0123369" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_1a" range="0.523599 2.61799" ref="1.39126" axis="-0.128184 0.47839 0.868741"/>
          <geom size="0.003 0.07" pos="0.00341222 -0.0610309 0.0341114" quat="0.506307 -0.861008 -0.0481388 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1a_end" size="0.002" pos="0.00682445 -0.122062 0.0682228"/>
        </body>
        <body name="rod1b" pos="0.0424686 -0.0425838 0.029716">
          <inertial pos="0.00341222 -0.0610309 0.0341114" quat="0.862265 0.50587 0.0210285 0.0123369" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_1b" range="0.523599 2.61799" ref="1.39126" axis="-0.128184 0.47839 0.868741"/>
          <geom size="0.003 0.07" pos="0.00341222 -0.0610309 0.0341114" quat="0.506307 -0.861008 -0.0481388 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod1b_end" size="0.002" pos="0.00682445 -0.122062 0.0682228"/>
        </body>
      </body>
    </body>
    <body name="crank2" pos="0.0739924 -0.07159 0">
      <inertial pos="0.0472306 -0.0126554 0.050091" quat="0.925565 0.0843622 0.367546 -0.0335006" mass="0.06" diaginertia="9.8135e-05 9.8135e-05 2.7e-07"/>
      <joint name="theta1_2" range="-0.785398 1.74533" ref="0.797463" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.258819 -0.965926 0"/>
      <geom size="0.006 0.07" pos="0.0472306 -0.0126554 0.050091" quat="0.377103 -0.239711 -0.894613 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee2" pos="0.0944612 -0.0253108 0.100182">
        <inertial pos="-0.0251742 0.0067454 0.014858" quat="0.417843 0.649789 0.570445 0.278881" mass="0.01" diaginertia="3.5625e-06 3.5625e-06 1.125e-06"/>
        <joint name="knee_2" range="0.261799 2.96706" ref="1.82599" axis="-0.258819 -0.965926 0"/>
        <geom size="0.005 0.03" pos="-0.0251742 0.0067454 0.014858" quat="0.502361 0.22379 0.835195 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.03" pos="-0.0503484 0.0134908 0.029716" quat="0.707107 0.683013 -0.183013 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod2a" pos="-0.0425838 0.0424686 0.029716">
          <inertial pos="-0.0545604 0.0275604 0.0341114" quat="0.460037 0.67475 0.536997 0.211454" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_2a" range="0.523599 2.61799" ref="1.39126" axis="0.47839 -0.128184 0.868741"/>
          <geom size="0.003 0.07" pos="-0.0545604 0.0275604 0.0341114" quat="0.506307 0.388815 0.769725 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2a_end" size="0.002" pos="-0.109121 0.0551207 0.0682228"/>
        </body>
        <body name="rod2b" pos="-0.0581129 -0.015487 0.029716">
          <inertial pos="-0.0545604 0.0275604 0.0341114" quat="0.460037 0.67475 0.536997 0.211454" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_2b" range="0.523599 2.61799" ref="1.39126" axis="0.47839 -0.128184 0.868741"/>
          <geom size="0.003 0.07" pos="-0.0545604 0.0275604 0.0341114" quat="0.506307 0.388815 0.769725 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod2b_end" size="0.002" pos="-0.109121 0.0551207 0.0682228"/>
        </body>
      </body>
    </body>
    <body name="crank3" pos="-0.0989949 -0.0282843 0">
      <inertial pos="-0.0345752 -0.0345752 0.050091" quat="0.923048 0.287632 -0.243874 -0.0759938" mass="0.06" diaginertia="9.8135e-05 9.8135e-05 2.7e-07"/>
      <joint name="theta1_3" range="-0.785398 1.74533" ref="0.797463" armature="0.000178763" damping="0.000119175" frictionloss="0.0077193" axis="-0.707107 0.707107 0"/>
      <geom size="0.006 0.07" pos="-0.0345752 -0.0345752 0.050091" quat="0.377103 -0.654902 0.654902 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.2 0.35 0.75 1"/>
      <body name="knee3" pos="-0.0691504 -0.0691504 0.100182">
        <inertial pos="0.0184288 0.0184288 0.014858" quat="0.464121 0.79884 -0.33089 -0.192245" mass="0.01" diaginertia="3.5625e-06 3.5625e-06 1.125e-06"/>
        <joint name="knee_3" range="0.261799 2.96706" ref="1.82599" axis="-0.707107 0.707107 0"/>
        <geom size="0.005 0.03" pos="0.0184288 0.0184288 0.014858" quat="0.502361 0.611405 -0.611405 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <geom size="0.004 0.03" pos="0.0368576 0.0368576 0.029716" quat="0.707107 -0.5 -0.5 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.35 0.35 0.35 1"/>
        <body name="rod3a" pos="0.0580708 0.0156444 0.029716">
          <inertial pos="0.0511482 0.0334705 0.0341114" quat="0.521897 0.16948 0.477099 0.686496" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_3a" range="0.523599 2.61799" ref="1.39126" axis="-0.350206 -0.350206 0.868741"/>
          <geom size="0.003 0.07" pos="0.0511482 0.0334705 0.0341114" quat="0.506307 0.472194 -0.721586 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3a_end" size="0.002" pos="0.102296 0.066941 0.0682228"/>
        </body>
        <body name="rod3b" pos="0.0156444 0.0580708 0.029716">
          <inertial pos="0.0511482 0.0334705 0.0341114" quat="0.521897 0.16948 0.477099 0.686496" mass="0.02" diaginertia="3.27117e-05 3.27117e-05 9e-08"/>
          <joint name="theta3_3b" range="0.523599 2.61799" ref="1.39126" axis="-0.350206 -0.350206 0.868741"/>
          <geom size="0.003 0.07" pos="0.0511482 0.0334705 0.0341114" quat="0.506307 0.472194 -0.721586 0" type="capsule" contype="0" conaffinity="0" group="1" rgba="0.85 0.55 0.15 1"/>
          <site name="rod3b_end" size="0.002" pos="0.102296 0.066941 0.0682228"/>
        </body>
      </body>
    </body>
    <body name="platform" pos="0 0 0.198121">
      <inertial pos="0 0 0" quat="0.5 0.5 -0.5 0.5" mass="0.1" diaginertia="1.28e-05 6.4e-06 6.4e-06"/>
      <joint name="platform_free" type="free"/>
      <geom size="0.016 0.003" type="cylinder" contype="0" conaffinity="0" group="1" rgba="0.15 0.65 0.35 1"/>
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

  <equality>
    <connect name="loop1a" site1="rod1a_end" site2="platform_ball1a" solref="0.002" solimp="0.9999 0.9999"/>
    <connect name="loop1b" site1="rod1b_end" site2="platform_ball1b" solref="0.002" solimp="0.9999 0.9999"/>
    <connect name="loop2a" site1="rod2a_end" site2="platform_ball2a" solref="0.002" solimp="0.9999 0.9999"/>
    <connect name="loop2b" site1="rod2b_end" site2="platform_ball2b" solref="0.002" solimp="0.9999 0.9999"/>
    <connect name="loop3a" site1="rod3a_end" site2="platform_ball3a" solref="0.002" solimp="0.9999 0.9999"/>
    <connect name="loop3b" site1="rod3b_end" site2="platform_ball3b" solref="0.002" solimp="0.9999 0.9999"/>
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
