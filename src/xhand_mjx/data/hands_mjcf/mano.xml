<mujoco model="mano">
  <compiler angle="radian"/>

  <option timestep="0.005" integrator="implicitfast"/>

  <size nkey="1"/>

  <worldbody>
    <body name="palm" pos="-0.016 0 -0.04" gravcomp="1">
      <joint name="hand_free" type="free"/>
      <geom name="palm_box0" size="0.014 0.0435 0.045" pos="0.002 -0.0015 0.035" type="box" rgba="0.55 0.55 0.6 1"/>
      <site name="kp_palm_root" size="0.004" group="4"/>
      <site name="kp_palm_centre" size="0.004" pos="0.016 0 0.04" group="4"/>
      <body name="pinky_link0" pos="0.009 -0.0413 0.0701" quat="0.952057 0.290513 -0.037806 0.0880955" gravcomp="1">
        <joint name="pinky_j0" range="-0.698132 0.349066" armature="0.001" damping="0.1" axis="0.998569 0 -0.0534732" limited="true"/>
        <joint name="pinky_j1" range="-0.174533 1.5708" armature="0.001" damping="0.1" axis="-0.00230718 0.999062 -0.0432412" limited="true"/>
        <geom name="pinky_link0_col" size="0.0085 0.01055" pos="0 0 0.01055" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
        <body name="pinky_link1" pos="0 0 0.0211" quat="0.999408 -0.021637 0.026751 0.000578673" gravcomp="1">
          <joint name="pinky_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="8.36065e-06 1 -2.33302e-05" limited="true"/>
          <geom name="pinky_link1_col" size="0.0085 0.00945" pos="0 0 0.00945" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
          <site name="kp_pinky_middle" size="0.003" pos="0 0 0.00945" group="4"/>
          <body name="pinky_link2" pos="0 0 0.0189" gravcomp="1">
            <joint name="pinky_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="8.36065e-06 1 -2.33302e-05" limited="true"/>
            <geom name="pinky_link2_col" size="0.0085 0.0059" pos="0 0 0.0059" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
            <site name="kp_pinky_tip" size="0.003" pos="0 0 0.0118" group="4"/>
          </body>
        </body>
      </body>
      <body name="ring_link0" pos="0.0049 -0.0239 0.0825" quat="0.997356 0.0668981 -0.025281 0.0129287" gravcomp="1">
        <joint name="ring_j0" range="-0.523599 0.349066" armature="0.001" damping="0.1" axis="0.992342 0 -0.123519" limited="true"/>
        <joint name="ring_j1" range="-0.174533 1.5708" armature="0.001" damping="0.1" axis="0.0185302 0.988652 0.149076" limited="true"/>
        <geom name="ring_link0_col" size="0.0085 0.0144" pos="0 0 0.0144" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
        <body name="ring_link1" pos="0 0 0.0288" quat="0.995248 0.075153 0.0617393 -0.00465648" gravcomp="1">
          <joint name="ring_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="-2.5463e-05 1 5.68985e-05" limited="true"/>
          <geom name="ring_link1_col" size="0.0085 0.0124" pos="0 0 0.0124" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
          <site name="kp_ring_middle" size="0.003" pos="0 0 0.0124" group="4"/>
          <body name="ring_link2" pos="0 0 0.0248" gravcomp="1">
            <joint name="ring_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="-2.5463e-05 1 5.68985e-05" limited="true"/>
            <geom name="ring_link2_col" size="0.0085 0.0086" pos="0 0 0.0086" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
            <site name="kp_ring_tip" size="0.003" pos="0 0 0.0172" group="4"/>
          </body>
        </body>
      </body>
      <body name="middle_link0" pos="0.0048 0 0.0946" quat="0.995819 0.0684561 -0.0138788 -0.0588701" gravcomp="1">
        <joint name="middle_j0" range="-0.523599 0.349066" armature="0.001" damping="0.1" axis="0.993702 0 -0.112054" limited="true"/>
        <joint name="middle_j1" range="-0.174533 1.5708" armature="0.001" damping="0.1" axis="-0.00110687 0.999948 -0.0101385" limited="true"/>
        <geom name="middle_link0_col" size="0.0085 0.01585" pos="0 0 0.01585" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
        <body name="middle_link1" pos="0 0 0.0317" quat="0.998412 -0.00507691 0.0560995 0.000285422" gravcomp="1">
          <joint name="middle_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="3.61618e-05 1 -2.89399e-05" limited="true"/>
          <geom name="middle_link1_col" size="0.0085 0.01165" pos="0 0 0.01165" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
          <site name="kp_middle_middle" size="0.003" pos="0 0 0.01165" group="4"/>
          <body name="middle_link2" pos="0 0 0.0233" gravcomp="1">
            <joint name="middle_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="3.61618e-05 1 -2.89399e-05" limited="true"/>
            <geom name="middle_link2_col" size="0.0085 0.00895" pos="0 0 0.00895" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
            <site name="kp_middle_tip" size="0.003" pos="0 0 0.0179" group="4"/>
          </body>
        </body>
      </body>
      <body name="index_link0" pos="0.0102 0.0234 0.087" quat="0.996995 -0.0553654 -0.0411254 -0.0352636" gravcomp="1">
        <joint name="index_j0" range="-0.349066 0.349066" armature="0.001" damping="0.1" axis="0.983808 0 -0.179225" limited="true"/>
        <joint name="index_j1" range="-0.174533 1.5708" armature="0.001" damping="0.1" axis="0.0131562 0.997299 0.0722635" limited="true"/>
        <geom name="index_link0_col" size="0.0085 0.0165" pos="0 0 0.0165" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
        <body name="index_link1" pos="0 0 0.033" quat="0.99527 0.0365958 0.0899318 -0.00330566" gravcomp="1">
          <joint name="index_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="-8.30082e-06 1 1.14099e-05" limited="true"/>
          <geom name="index_link1_col" size="0.0085 0.0111" pos="0 0 0.0111" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
          <site name="kp_index_middle" size="0.003" pos="0 0 0.0111" group="4"/>
          <body name="index_link2" pos="0 0 0.0222" gravcomp="1">
            <joint name="index_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="-8.30082e-06 1 1.14099e-05" limited="true"/>
            <geom name="index_link2_col" size="0.0085 0.00845" pos="0 0 0.00845" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
            <site name="kp_index_tip" size="0.003" pos="0 0 0.0169" group="4"/>
          </body>
        </body>
      </body>
      <body name="thumb_link0" pos="0.0185 0.0253 0.0225" quat="0.781212 -0.400994 -0.188529 -0.439737" gravcomp="1">
        <joint name="thumb_j0" range="-0.174533 2.61799" armature="0.001" damping="0.1" axis="-0.588359 0.572027 -0.571505" limited="true"/>
        <joint name="thumb_j1" range="-0.698132 0.698132" armature="0.001" damping="0.1" axis="-0.697049 -0.717024 1.23801e-05" limited="true"/>
        <geom name="thumb_link0_col" size="0.0095 0.0154" pos="0 0 0.0154" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
        <body name="thumb_link1" pos="0 0 0.0308" quat="0.982272 -0.0124842 0.18703 0.00237631" gravcomp="1">
          <joint name="thumb_j2" range="0 1.74533" armature="0.001" damping="0.1" axis="-3.56261e-05 1 6.60043e-05" limited="true"/>
          <geom name="thumb_link1_col" size="0.0095 0.01355" pos="0 0 0.01355" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
          <site name="kp_thumb_middle" size="0.003" pos="0 0 0.01355" group="4"/>
          <body name="thumb_link2" pos="0 0 0.0271" gravcomp="1">
            <joint name="thumb_j3" range="0 1.74533" armature="0.001" damping="0.1" axis="-3.56261e-05 1 6.60043e-05" limited="true"/>
            <geom name="thumb_link2_col" size="0.0095 0.0126" pos="0 0 0.0126" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
            <site name="kp_thumb_tip" size="0.003" pos="0 0 0.0252" group="4"/>
          </body>
        </body>
      </body>
      <body name="palm_frame" pos="0.016 0 0.04" gravcomp="1">
        <site name="palm_frame" size="0.004" group="4"/>
      </body>
    </body>
    <body name="wrist_target" mocap="true">
      <site name="wrist_target" group="4"/>
    </body>
  </worldbody>

  <contact>
    <exclude name="rest_palm_thumb_link1" body1="palm" body2="thumb_link1"/>
  </contact>

  <equality>
    <weld name="wrist_weld" body1="wrist_target" body2="palm_frame" relpose="0 0 0 1 0 0 0" solref="0.01"/>
  </equality>

  <actuator>
    <general name="act_pinky_j0" joint="pinky_j0" ctrlrange="-0.698132 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j1" joint="pinky_j1" ctrlrange="-0.174533 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j2" joint="pinky_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j3" joint="pinky_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j0" joint="ring_j0" ctrlrange="-0.523599 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j1" joint="ring_j1" ctrlrange="-0.174533 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j2" joint="ring_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j3" joint="ring_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j0" joint="middle_j0" ctrlrange="-0.523599 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j1" joint="middle_j1" ctrlrange="-0.174533 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j2" joint="middle_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j3" joint="middle_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j0" joint="index_j0" ctrlrange="-0.349066 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j1" joint="index_j1" ctrlrange="-0.174533 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j2" joint="index_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j3" joint="index_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j0" joint="thumb_j0" ctrlrange="-0.174533 2.61799" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j1" joint="thumb_j1" ctrlrange="-0.698132 0.698132" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j2" joint="thumb_j2" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j3" joint="thumb_j3" ctrlrange="0 1.74533" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
  </actuator>

  <keyframe>
    <key name="rest"/>
  </keyframe>
</mujoco>
