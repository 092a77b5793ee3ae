<mujoco model="shadow">
  <compiler angle="radian"/>

  <option timestep="0.005" integrator="implicitfast"/>

  <size nkey="1"/>

  <worldbody>
    <body name="palm" pos="-0.012 0 -0.05" gravcomp="1">
      <joint name="hand_free" type="free"/>
      <geom name="palm_box0" size="0.012 0.041 0.0495" pos="0 0.001 0.0385" type="box" rgba="0.55 0.55 0.6 1"/>
      <geom name="palm_box1" size="0.0085 0.02 0.015" pos="0.0135 0.022 0.004" type="box" rgba="0.55 0.55 0.6 1"/>
      <site name="kp_palm_root" size="0.004" group="4"/>
      <site name="kp_palm_centre" size="0.004" pos="0.012 0 0.05" group="4"/>
      <body name="pinky_link0" pos="0 -0.033 0.0207" gravcomp="1">
        <joint name="pinky_j0" range="0 0.785398" armature="0.001" damping="0.1" axis="0 0.57357 0.819157" limited="true"/>
        <geom name="pinky_link0_col" size="0.009 0.0329" pos="0 0 0.0329" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
        <body name="pinky_link1" pos="0 0 0.0658" gravcomp="1">
          <joint name="pinky_j1" range="-0.349066 0.349066" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
          <joint name="pinky_j2" range="-0.261799 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="pinky_link1_col" size="0.009 0.0225" pos="0 0 0.0225" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
          <body name="pinky_link2" pos="0 0 0.045" gravcomp="1">
            <joint name="pinky_j3" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="pinky_link2_col" size="0.009 0.0125" pos="0 0 0.0125" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
            <site name="kp_pinky_middle" size="0.003" pos="0 0 0.0125" group="4"/>
            <body name="pinky_link3" pos="0 0 0.025" gravcomp="1">
              <joint name="pinky_j4" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
              <geom name="pinky_link3_col" size="0.009 0.0115" pos="0 0 0.0115" quat="0 1 0 0" type="capsule" rgba="0.85 0.45 0.35 1"/>
              <site name="kp_pinky_tip" size="0.003" pos="0 0 0.023" group="4"/>
            </body>
          </body>
        </body>
      </body>
      <body name="ring_link0" pos="0 -0.011 0.095" gravcomp="1">
        <joint name="ring_j0" range="-0.349066 0.349066" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
        <joint name="ring_j1" range="-0.261799 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="ring_link0_col" size="0.009 0.0225" pos="0 0 0.0225" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
        <body name="ring_link1" pos="0 0 0.045" gravcomp="1">
          <joint name="ring_j2" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="ring_link1_col" size="0.009 0.0125" pos="0 0 0.0125" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
          <site name="kp_ring_middle" size="0.003" pos="0 0 0.0125" group="4"/>
          <body name="ring_link2" pos="0 0 0.025" gravcomp="1">
            <joint name="ring_j3" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="ring_link2_col" size="0.009 0.0115" pos="0 0 0.0115" quat="0 1 0 0" type="capsule" rgba="0.85 0.75 0.3 1"/>
            <site name="kp_ring_tip" size="0.003" pos="0 0 0.023" group="4"/>
          </body>
        </body>
      </body>
      <body name="middle_link0" pos="0 0.011 0.099" gravcomp="1">
        <joint name="middle_j0" range="-0.349066 0.349066" armature="0.001" damping="0.1" axis="1 0 0" limited="true"/>
        <joint name="middle_j1" range="-0.261799 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="middle_link0_col" size="0.009 0.0225" pos="0 0 0.0225" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
        <body name="middle_link1" pos="0 0 0.045" gravcomp="1">
          <joint name="middle_j2" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="middle_link1_col" size="0.009 0.0125" pos="0 0 0.0125" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
          <site name="kp_middle_middle" size="0.003" pos="0 0 0.0125" group="4"/>
          <body name="middle_link2" pos="0 0 0.025" gravcomp="1">
            <joint name="middle_j3" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="middle_link2_col" size="0.009 0.0115" pos="0 0 0.0115" quat="0 1 0 0" type="capsule" rgba="0.4 0.75 0.4 1"/>
            <site name="kp_middle_tip" size="0.003" pos="0 0 0.023" group="4"/>
          </body>
        </body>
      </body>
      <body name="index_link0" pos="0 0.033 0.095" gravcomp="1">
        <joint name="index_j0" range="-0.349066 0.349066" armature="0.001" damping="0.1" axis="1 0 0" limited="true"/>
        <joint name="index_j1" range="-0.261799 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
        <geom name="index_link0_col" size="0.009 0.0225" pos="0 0 0.0225" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
        <body name="index_link1" pos="0 0 0.045" gravcomp="1">
          <joint name="index_j2" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="index_link1_col" size="0.009 0.0125" pos="0 0 0.0125" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
          <site name="kp_index_middle" size="0.003" pos="0 0 0.0125" group="4"/>
          <body name="index_link2" pos="0 0 0.025" gravcomp="1">
            <joint name="index_j3" range="0 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="index_link2_col" size="0.009 0.0115" pos="0 0 0.0115" quat="0 1 0 0" type="capsule" rgba="0.35 0.6 0.85 1"/>
            <site name="kp_index_tip" size="0.003" pos="0 0 0.023" group="4"/>
          </body>
        </body>
      </body>
      <body name="thumb_link0" pos="0.0086 0.034 0.029" quat="0.653281 -0.270598 -0.270598 -0.653281" gravcomp="1">
        <joint name="thumb_j0" range="-1.0472 1.0472" armature="0.001" damping="0.1" axis="0 0 -1" limited="true"/>
        <joint name="thumb_j1" range="0 1.22173" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
        <geom name="thumb_link0_col" size="0.0105 0.019" pos="0 0 0.019" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
        <body name="thumb_link1" pos="0 0 0.038" gravcomp="1">
          <joint name="thumb_j2" range="-0.20944 0.20944" armature="0.001" damping="0.1" axis="-1 0 0" limited="true"/>
          <joint name="thumb_j3" range="-0.698132 0.698132" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
          <geom name="thumb_link1_col" size="0.0105 0.016" pos="0 0 0.016" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
          <site name="kp_thumb_middle" size="0.003" pos="0 0 0.016" group="4"/>
          <body name="thumb_link2" pos="0 0 0.032" gravcomp="1">
            <joint name="thumb_j4" range="-0.261799 1.5708" armature="0.001" damping="0.1" axis="0 1 0" limited="true"/>
            <geom name="thumb_link2_col" size="0.0105 0.01225" pos="0 0 0.01225" quat="0 1 0 0" type="capsule" rgba="0.65 0.45 0.8 1"/>
            <site name="kp_thumb_tip" size="0.003" pos="0 0 0.0245" group="4"/>
          </body>
        </body>
      </body>
      <body name="palm_frame" pos="0.012 0 0.05" gravcomp="1">
        <site name="palm_frame" size="0.004" group="4"/>
      </body>
    </body>
    <body name="wrist_target" mocap="true">
      <site name="wrist_target" group="4"/>
    </body>
  </worldbody>

  <contact>
    <exclude name="rest_palm_pinky_link1" body1="palm" body2="pinky_link1"/>
  </contact>

  <equality>
    <weld name="wrist_weld" body1="wrist_target" body2="palm_frame" relpose="0 0 0 1 0 0 0" solref="0.01"/>
    <joint name="couple_pinky_j4" joint1="pinky_j4" joint2="pinky_j3" polycoef="0 0.8 0 0 0" solref="0.01"/>
    <joint name="couple_ring_j3" joint1="ring_j3" joint2="ring_j2" polycoef="0 0.8 0 0 0" solref="0.01"/>
    <joint name="couple_middle_j3" joint1="middle_j3" joint2="middle_j2" polycoef="0 0.8 0 0 0" solref="0.01"/>
    <joint name="couple_index_j3" joint1="index_j3" joint2="index_j2" polycoef="0 0.8 0 0 0" solref="0.01"/>
  </equality>

  <actuator>
    <general name="act_pinky_j0" joint="pinky_j0" ctrlrange="0 0.785398" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j1" joint="pinky_j1" ctrlrange="-0.349066 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j2" joint="pinky_j2" ctrlrange="-0.261799 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_pinky_j3" joint="pinky_j3" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j0" joint="ring_j0" ctrlrange="-0.349066 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j1" joint="ring_j1" ctrlrange="-0.261799 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_ring_j2" joint="ring_j2" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j0" joint="middle_j0" ctrlrange="-0.349066 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j1" joint="middle_j1" ctrlrange="-0.261799 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_middle_j2" joint="middle_j2" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j0" joint="index_j0" ctrlrange="-0.349066 0.349066" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j1" joint="index_j1" ctrlrange="-0.261799 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_index_j2" joint="index_j2" ctrlrange="0 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j0" joint="thumb_j0" ctrlrange="-1.0472 1.0472" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j1" joint="thumb_j1" ctrlrange="0 1.22173" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j2" joint="thumb_j2" ctrlrange="-0.20944 0.20944" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j3" joint="thumb_j3" ctrlrange="-0.698132 0.698132" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
    <general name="act_thumb_j4" joint="thumb_j4" ctrlrange="-0.261799 1.5708" ctrllimited="true" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="2" biasprm="0 -2"/>
  </actuator>

  <keyframe>
    <key name="rest"/>
  </keyframe>
</mujoco>
