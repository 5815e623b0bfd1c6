<mujoco model="carry-box-0">
  <compiler angle="radian" inertiafromgeom="false"/>

  <option timestep="0.005" integrator="implicitfast" cone="elliptic"/>

  <worldbody>
    <geom name="floor" size="10 10 0.05" type="plane" conaffinity="3" friction="0.8"/>
    <body name="pelvis">
      <inertial pos="0 0 -0.07605" quat="1 0 -0.000399148 0" mass="3.813" diaginertia="0.010549 0.0093089 0.0079184"/>
      <joint name="floating_base" type="free"/>
      <geom name="pelvis" size="0.075" pos="0 0 -0.07" contype="2" friction="0.8"/>
      <body name="pelvis_contour_link">
        <inertial pos="0 0 0" mass="0.001" diaginertia="1e-07 1e-07 1e-07"/>
      </body>
      <body name="left_hip_pitch_link" pos="0 0.064452 -0.1027">
        <inertial pos="0.002741 0.047791 -0.02606" quat="0.954862 0.293964 0.0302556 0.0301222" mass="1.35" diaginertia="0.00181517 0.00153422 0.00116212"/>
        <joint name="left_hip_pitch_joint" range="-2.5307 2.8798" armature="0.0101775" axis="0 1 0" limited="true"/>
        <body name="left_hip_roll_link" pos="0 0.052 -0.030465" quat="0.996179 0 -0.0873386 0">
          <inertial pos="0.029812 -0.001045 -0.087934" quat="0.977808 -1.97102e-05 0.205576 -0.0403793" mass="1.52" diaginertia="0.00254986 0.00241169 0.00148755"/>
          <joint name="left_hip_roll_joint" range="-0.5236 2.9671" armature="0.0251019" axis="1 0 0" limited="true"/>
          <body name="left_hip_yaw_link" pos="0.025001 0 -0.12412">
            <inertial pos="-0.057709 -0.010981 -0.15078" quat="0.600598 0.15832 0.223482 0.751181" mass="1.702" diaginertia="0.00776166 0.00717575 0.00160139"/>
            <joint name="left_hip_yaw_joint" range="-2.7576 2.7576" armature="0.0101775" limited="true"/>
            <geom name="left_thigh" size="0.055 0.0738309" pos="-0.035 0.001 -0.095" quat="0.969637 0.0069843 0.244451 0" type="capsule" contype="2" friction="0.8"/>
            <body name="left_knee_link" pos="-0.078273 0.0021489 -0.17734" quat="0.996179 0 0.0873386 0">
              <inertial pos="0.005457 0.003964 -0.12074" quat="0.923418 -0.0327699 0.0158246 0.382067" mass="1.932" diaginertia="0.0113804 0.0112778 0.00146458"/>
              <joint name="left_knee_joint" range="-0.087267 2.8798" armature="0.0251019" axis="0 1 0" limited="true"/>
              <geom name="left_shin" size="0.045 0.1" pos="0 0 -0.15" type="capsule" contype="2" friction="0.8"/>
              <body name="left_ankle_pitch_link" pos="0 -9.4445e-05 -0.30001">
                <inertial pos="-0.007269 0 0.011137" quat="0.603053 0.369225 0.369225 0.603053" mass="0.074" diaginertia="1.89e-05 1.40805e-05 6.9195e-06"/>
                <joint name="left_ankle_pitch_joint" range="-0.87267 0.5236" armature="0.00721945" axis="0 1 0" limited="true"/>
                <body name="left_ankle_roll_link" pos="0 0 -0.017558">
                  <inertial pos="0.026505 0 -0.016425" quat="-0.000481092 0.728482 -0.000618967 0.685065" mass="0.608" diaginertia="0.00167218 0.0016161 0.000217621"/>
                  <joint name="left_ankle_roll_joint" range="-0.2618 0.2618" armature="0.00721945" axis="1 0 0" limited="true"/>
                  <geom name="left_sole_heel_outer" size="0.01 0.04" pos="-0.01 0.026 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                  <geom name="left_sole_toe_outer" size="0.01 0.04" pos="0.08 0.028 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                  <geom name="left_sole_heel_inner" size="0.01 0.04" pos="-0.01 -0.026 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                  <geom name="left_sole_toe_inner" size="0.01 0.04" pos="0.08 -0.028 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_pitch_link" pos="0 -0.064452 -0.1027">
        <inertial pos="0.002741 -0.047791 -0.02606" quat="0.954862 -0.293964 0.0302556 -0.0301222" mass="1.35" diaginertia="0.00181517 0.00153422 0.00116212"/>
        <joint name="right_hip_pitch_joint" range="-2.5307 2.8798" armature="0.0101775" axis="0 1 0" limited="true"/>
        <body name="right_hip_roll_link" pos="0 -0.052 -0.030465" quat="0.996179 0 -0.0873386 0">
          <inertial pos="0.029812 0.001045 -0.087934" quat="0.977808 1.97102e-05 0.205576 0.0403793" mass="1.52" diaginertia="0.00254986 0.00241169 0.00148755"/>
          <joint name="right_hip_roll_joint" range="-2.9671 0.5236" armature="0.0251019" axis="1 0 0" limited="true"/>
          <body name="right_hip_yaw_link" pos="0.025001 0 -0.12412">
            <inertial pos="-0.057709 0.010981 -0.15078" quat="0.751181 0.223482 0.15832 0.600598" mass="1.702" diaginertia="0.00776166 0.00717575 0.00160139"/>
            <joint name="right_hip_yaw_joint" range="-2.7576 2.7576" armature="0.0101775" limited="true"/>
            <geom name="right_thigh" size="0.055 0.0738309" pos="-0.035 -0.001 -0.095" quat="0.969637 -0.0069843 0.244451 0" type="capsule" contype="2" friction="0.8"/>
            <body name="right_knee_link" pos="-0.078273 -0.0021489 -0.17734" quat="0.996179 0 0.0873386 0">
              <inertial pos="0.005457 -0.003964 -0.12074" quat="0.923439 0.0345276 0.0116333 -0.382012" mass="1.932" diaginertia="0.011374 0.0112843 0.00146452"/>
              <joint name="right_knee_joint" range="-0.087267 2.8798" armature="0.0251019" axis="0 1 0" limited="true"/>
              <geom name="right_shin" size="0.045 0.1" pos="0 0 -0.15" type="capsule" contype="2" friction="0.8"/>
              <body name="right_ankle_pitch_link" pos="0 9.4445e-05 -0.30001">
                <inertial pos="-0.007269 0 0.011137" quat="0.603053 0.369225 0.369225 0.603053" mass="0.074" diaginertia="1.89e-05 1.40805e-05 6.9195e-06"/>
                <joint name="right_ankle_pitch_joint" range="-0.87267 0.5236" armature="0.00721945" axis="0 1 0" limited="true"/>
                <body name="right_ankle_roll_link" pos="0 0 -0.017558">
                  <inertial pos="0.026505 0 -0.016425" quat="0.000481092 0.728482 0.000618967 0.685065" mass="0.608" diaginertia="0.00167218 0.0016161 0.000217621"/>
                  <joint name="right_ankle_roll_joint" range="-0.2618 0.2618" armature="0.00721945" axis="1 0 0" limited="true"/>
                  <geom name="right_sole_heel_outer" size="0.01 0.04" pos="-0.01 -0.026 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                  <geom name="right_sole_toe_outer" size="0.01 0.04" pos="0.08 -0.028 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                  <geom name="right_sole_heel_inner" size="0.01 0.04" pos="-0.01 0.026 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                  <geom name="right_sole_toe_inner" size="0.01 0.04" pos="0.08 0.028 -0.025" quat="0.707107 0 -0.707107 0" type="capsule" contype="2" friction="0.8"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="waist_yaw_link">
        <inertial pos="0.003494 0.000233 0.018034" quat="0.289697 0.591001 -0.337795 0.672821" mass="0.214" diaginertia="0.000163531 0.000107714 0.000102205"/>
        <joint name="waist_yaw_joint" range="-2.618 2.618" armature="0.0101775" limited="true"/>
        <body name="waist_roll_link" pos="-0.0039635 0 0.044">
          <inertial pos="0 2.3e-05 0" quat="0.5 0.5 -0.5 0.5" mass="0.086" diaginertia="8.245e-06 7.079e-06 6.339e-06"/>
          <joint name="waist_roll_joint" range="-0.52 0.52" armature="0.00721945" axis="1 0 0" limited="true"/>
          <body name="torso_link">
            <inertial pos="0.000931 0.000346 0.15082" quat="0.99965 -0.000442591 0.0264193 0.00143178" mass="6.78" diaginertia="0.0591438 0.0470139 0.0255583"/>
            <joint name="waist_pitch_joint" range="-0.52 0.52" armature="0.00721945" axis="0 1 0" limited="true"/>
            <geom name="torso" size="0.075 0.1 0.15" pos="0.005 0 0.16" type="box" contype="2" friction="0.8"/>
            <body name="logo_link" pos="0.0039635 0 -0.044">
              <inertial pos="0 0 0" mass="0.001" diaginertia="1e-07 1e-07 1e-07"/>
            </body>
            <body name="head_link" pos="0.0039635 0 -0.044">
              <inertial pos="0.005267 0.000299 0.449869" quat="0.698214 0.0103452 0.0112082 0.715727" mass="1.036" diaginertia="0.00418528 0.00408711 0.00180579"/>
              <geom name="head" size="0.085" pos="0.004 0 0.428" contype="2" friction="0.8"/>
            </body>
            <body name="imu_in_torso" pos="-0.03959 -0.00224 0.14792"/>
            <body name="d435_link" pos="0.0576235 0.01753 0.42987" quat="0.91496 0 0.403545 0"/>
            <body name="mid360_link" pos="0.0002835 3e-05 0.41618" quat="0.999799 0 0.0200699 0"/>
            <body name="left_shoulder_pitch_link" pos="0.0039563 0.10022 0.24778" quat="0.990264 0.139201 1.38722e-05 -9.86868e-05">
              <inertial pos="0 0.035892 -0.011628" quat="0.654152 0.0130458 -0.326267 0.68225" mass="0.718" diaginertia="0.000465864 0.000432842 0.000406394"/>
              <joint name="left_shoulder_pitch_joint" range="-3.0892 2.6704" armature="0.00360972" axis="0 1 0" limited="true"/>
              <body name="left_shoulder_roll_link" pos="0 0.038 -0.013831" quat="0.990268 -0.139172 0 0">
                <inertial pos="-0.000227 0.00727 -0.063243" quat="0.701256 -0.0196219 -0.00710356 0.712604" mass="0.643" diaginertia="0.000691311 0.000618011 0.000388977"/>
                <joint name="left_shoulder_roll_joint" range="-1.5882 2.2515" armature="0.00360972" axis="1 0 0" limited="true"/>
                <body name="left_shoulder_yaw_link" pos="0 0.00624 -0.1032">
                  <inertial pos="0.010773 -0.002949 -0.072009" quat="0.716879 -0.0964829 -0.0679942 0.687134" mass="0.734" diaginertia="0.00106187 0.00103217 0.000400661"/>
                  <joint name="left_shoulder_yaw_joint" range="-2.618 2.618" armature="0.00360972" limited="true"/>
                  <geom name="left_upper_arm" size="0.038 0.0305941" pos="0.006 0 -0.04" quat="0.995133 0 -0.0985376 0" type="capsule" contype="2" friction="0.8"/>
                  <body name="left_elbow_link" pos="0.015783 0 -0.080518">
                    <inertial pos="0.064956 0.004454 -0.010062" quat="0.541765 0.636132 0.388821 0.388129" mass="0.6" diaginertia="0.000443035 0.000421612 0.000259353"/>
                    <joint name="left_elbow_joint" range="-1.0472 2.0944" armature="0.00360972" axis="0 1 0" limited="true"/>
                    <geom name="left_forearm" size="0.032 0.0401995" pos="0.05 0 -0.004" quat="0.741453 0 -0.671005 0" type="capsule" contype="2" friction="0.8"/>
                    <body name="left_wrist_roll_link" pos="0.1 0.00188791 -0.01">
                      <inertial pos="0.0171394 0.000537591 4.8864e-07" quat="0.575338 0.411667 -0.574906 0.411094" mass="0.085445" diaginertia="5.48211e-05 4.96646e-05 3.57798e-05"/>
                      <joint name="left_wrist_roll_joint" range="-1.97222 1.97222" armature="0.00360972" axis="1 0 0" limited="true"/>
                      <body name="left_wrist_pitch_link" pos="0.038 0 0">
                        <inertial pos="0.0229999 -0.00111685 -0.00111658" quat="0.249997 0.661363 0.293035 0.643608" mass="0.48405" diaginertia="0.000430353 0.000429873 0.000164648"/>
                        <joint name="left_wrist_pitch_joint" range="-1.61443 1.61443" armature="0.00425" axis="0 1 0" limited="true"/>
                        <body name="left_wrist_yaw_link" pos="0.046 0 0">
                          <inertial pos="0.0220038 0.000494851 0.000538611" quat="0.682761 -0.121337 -0.135119 0.707713" mass="0.0845765" diaginertia="5.97564e-05 5.09807e-05 3.75684e-05"/>
                          <joint name="left_wrist_yaw_joint" range="-1.61443 1.61443" armature="0.00425" limited="true"/>
                          <body name="left_rubber_hand" pos="0.0415 0.003 0">
                            <inertial pos="0.0536131 -0.00295905 0.00215413" quat="0.538123 0.552264 0.435405 0.464597" mass="0.17" diaginertia="0.000288486 0.000218824 9.39911e-05"/>
                            <geom name="left_hand_rear" size="0.035" pos="0.045 -0.0145 0.01" contype="2" friction="0.8"/>
                            <geom name="left_hand_front" size="0.035" pos="0.095 -0.0145 0.01" contype="2" friction="0.8"/>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="right_shoulder_pitch_link" pos="0.0039563 -0.10021 0.24778" quat="0.990264 -0.139201 1.38722e-05 9.86868e-05">
              <inertial pos="0 -0.035892 -0.011628" quat="0.68225 -0.326267 0.0130458 0.654152" mass="0.718" diaginertia="0.000465864 0.000432842 0.000406394"/>
              <joint name="right_shoulder_pitch_joint" range="-3.0892 2.6704" armature="0.00360972" axis="0 1 0" limited="true"/>
              <body name="right_shoulder_roll_link" pos="0 -0.038 -0.013831" quat="0.990268 0.139172 0 0">
                <inertial pos="-0.000227 -0.00727 -0.063243" quat="0.712604 -0.00710356 -0.0196219 0.701256" mass="0.643" diaginertia="0.000691311 0.000618011 0.000388977"/>
                <joint name="right_shoulder_roll_joint" range="-2.2515 1.5882" armature="0.00360972" axis="1 0 0" limited="true"/>
                <body name="right_shoulder_yaw_link" pos="0 -0.00624 -0.1032">
                  <inertial pos="0.010773 0.002949 -0.072009" quat="0.687134 -0.0679942 -0.0964829 0.716879" mass="0.734" diaginertia="0.00106187 0.00103217 0.000400661"/>
                  <joint name="right_shoulder_yaw_joint" range="-2.618 2.618" armature="0.00360972" limited="true"/>
                  <geom name="right_upper_arm" size="0.038 0.0305941" pos="0.006 0 -0.04" quat="0.995133 0 -0.0985376 0" type="capsule" contype="2" friction="0.8"/>
                  <body name="right_elbow_link" pos="0.015783 0 -0.080518">
                    <inertial pos="0.064956 -0.004454 -0.010062" quat="0.388129 0.388821 0.636132 0.541765" mass="0.6" diaginertia="0.000443035 0.000421612 0.000259353"/>
                    <joint name="right_elbow_joint" range="-1.0472 2.0944" armature="0.00360972" axis="0 1 0" limited="true"/>
                    <geom name="right_forearm" size="0.032 0.0401995" pos="0.05 0 -0.004" quat="0.741453 0 -0.671005 0" type="capsule" contype="2" friction="0.8"/>
                    <body name="right_wrist_roll_link" pos="0.1 -0.00188791 -0.01">
                      <inertial pos="0.0171394 -0.000537591 4.8864e-07" quat="0.411667 0.575338 -0.411094 0.574906" mass="0.085445" diaginertia="5.48211e-05 4.96646e-05 3.57798e-05"/>
                      <joint name="right_wrist_roll_joint" range="-1.97222 1.97222" armature="0.00360972" axis="1 0 0" limited="true"/>
                      <body name="right_wrist_pitch_link" pos="0.038 0 0">
                        <inertial pos="0.0229999 0.00111685 -0.00111658" quat="0.643608 0.293035 0.661363 0.249997" mass="0.48405" diaginertia="0.000430353 0.000429873 0.000164648"/>
                        <joint name="right_wrist_pitch_joint" range="-1.61443 1.61443" armature="0.00425" axis="0 1 0" limited="true"/>
                        <body name="right_wrist_yaw_link" pos="0.046 0 0">
                          <inertial pos="0.0220038 -0.000494851 0.000538611" quat="0.707713 -0.135119 -0.121337 0.682761" mass="0.0845765" diaginertia="5.97564e-05 5.09807e-05 3.75684e-05"/>
                          <joint name="right_wrist_yaw_joint" range="-1.61443 1.61443" armature="0.00425" limited="true"/>
                          <body name="right_rubber_hand" pos="0.0415 -0.003 0">
                            <inertial pos="0.0536131 0.00295905 0.00215413" quat="0.464597 0.435405 0.552264 0.538123" mass="0.17" diaginertia="0.000288486 0.000218824 9.39911e-05"/>
                            <geom name="right_hand_rear" size="0.035" pos="0.045 0.0145 0.01" contype="2" friction="0.8"/>
                            <geom name="right_hand_front" size="0.035" pos="0.095 0.0145 0.01" contype="2" friction="0.8"/>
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
      </body>
      <body name="imu_in_pelvis" pos="0.04525 0 -0.08339"/>
    </body>
    <body name="box" pos="1.30546 -1.10664 0.165772" quat="0.270668 0 0 0.962673">
      <inertial pos="0 0 0" quat="0.707107 0.707107 0 0" mass="2" diaginertia="0.0388899 0.0386312 0.0363817"/>
      <joint name="box" type="free"/>
      <geom name="box_0" size="0.164597 0.175655 0.165772" type="box" conaffinity="3" friction="0.8"/>
    </body>
  </worldbody>

  <actuator>
    <general name="left_hip_pitch" joint="left_hip_pitch_joint" forcelimited="true" forcerange="-88 88" input="pos" biastype="affine" gainprm="40.1792" biasprm="0 -40.1792 -2.55789"/>
    <general name="left_hip_roll" joint="left_hip_roll_joint" forcelimited="true" forcerange="-139 139" input="pos" biastype="affine" gainprm="99.0984" biasprm="0 -99.0984 -6.3088"/>
    <general name="left_hip_yaw" joint="left_hip_yaw_joint" forcelimited="true" forcerange="-88 88" input="pos" biastype="affine" gainprm="40.1792" biasprm="0 -40.1792 -2.55789"/>
    <general name="left_knee" joint="left_knee_joint" forcelimited="true" forcerange="-139 139" input="pos" biastype="affine" gainprm="99.0984" biasprm="0 -99.0984 -6.3088"/>
    <general name="left_ankle_pitch" joint="left_ankle_pitch_joint" forcelimited="true" forcerange="-50 50" input="pos" biastype="affine" gainprm="28.5012" biasprm="0 -28.5012 -1.81445"/>
    <general name="left_ankle_roll" joint="left_ankle_roll_joint" forcelimited="true" forcerange="-50 50" input="pos" biastype="affine" gainprm="28.5012" biasprm="0 -28.5012 -1.81445"/>
    <general name="right_hip_pitch" joint="right_hip_pitch_joint" forcelimited="true" forcerange="-88 88" input="pos" biastype="affine" gainprm="40.1792" biasprm="0 -40.1792 -2.55789"/>
    <general name="right_hip_roll" joint="right_hip_roll_joint" forcelimited="true" forcerange="-139 139" input="pos" biastype="affine" gainprm="99.0984" biasprm="0 -99.0984 -6.3088"/>
    <general name="right_hip_yaw" joint="right_hip_yaw_joint" forcelimited="true" forcerange="-88 88" input="pos" biastype="affine" gainprm="40.1792" biasprm="0 -40.1792 -2.55789"/>
    <general name="right_knee" joint="right_knee_joint" forcelimited="true" forcerange="-139 139" input="pos" biastype="affine" gainprm="99.0984" biasprm="0 -99.0984 -6.3088"/>
    <general name="right_ankle_pitch" joint="right_ankle_pitch_joint" forcelimited="true" forcerange="-50 50" input="pos" biastype="affine" gainprm="28.5012" biasprm="0 -28.5012 -1.81445"/>
    <general name="right_ankle_roll" joint="right_ankle_roll_joint" forcelimited="true" forcerange="-50 50" input="pos" biastype="affine" gainprm="28.5012" biasprm="0 -28.5012 -1.81445"/>
    <general name="waist_yaw" joint="waist_yaw_joint" forcelimited="true" forcerange="-88 88" input="pos" biastype="affine" gainprm="40.1792" biasprm="0 -40.1792 -2.55789"/>
    <general name="waist_roll" joint="waist_roll_joint" forcelimited="true" forcerange="-50 50" input="pos" biastype="affine" gainprm="28.5012" biasprm="0 -28.5012 -1.81445"/>
    <general name="waist_pitch" joint="waist_pitch_joint" forcelimited="true" forcerange="-50 50" input="pos" biastype="affine" gainprm="28.5012" biasprm="0 -28.5012 -1.81445"/>
    <general name="left_shoulder_pitch" joint="left_shoulder_pitch_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="left_shoulder_roll" joint="left_shoulder_roll_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="left_shoulder_yaw" joint="left_shoulder_yaw_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="left_elbow" joint="left_elbow_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="left_wrist_roll" joint="left_wrist_roll_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="left_wrist_pitch" joint="left_wrist_pitch_joint" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="16.7783" biasprm="0 -16.7783 -1.06814"/>
    <general name="left_wrist_yaw" joint="left_wrist_yaw_joint" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="16.7783" biasprm="0 -16.7783 -1.06814"/>
    <general name="right_shoulder_pitch" joint="right_shoulder_pitch_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="right_shoulder_roll" joint="right_shoulder_roll_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="right_shoulder_yaw" joint="right_shoulder_yaw_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="right_elbow" joint="right_elbow_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="right_wrist_roll" joint="right_wrist_roll_joint" forcelimited="true" forcerange="-25 25" input="pos" biastype="affine" gainprm="14.2506" biasprm="0 -14.2506 -0.907223"/>
    <general name="right_wrist_pitch" joint="right_wrist_pitch_joint" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="16.7783" biasprm="0 -16.7783 -1.06814"/>
    <general name="right_wrist_yaw" joint="right_wrist_yaw_joint" forcelimited="true" forcerange="-5 5" input="pos" biastype="affine" gainprm="16.7783" biasprm="0 -16.7783 -1.06814"/>
  </actuator>

  <sensor>
    <contact body1="left_rubber_hand" name="env_contact_left_rubber_hand"/>
    <contact body1="right_rubber_hand" name="env_contact_right_rubber_hand"/>
    <contact body1="left_ankle_roll_link" name="env_contact_left_ankle_roll_link"/>
    <contact body1="right_ankle_roll_link" name="env_contact_right_ankle_roll_link"/>

    <actuatorfrc actuator="left_hip_pitch" name="env_force_left_hip_pitch_joint"/>

    <actuatorfrc actuator="left_hip_roll" name="env_force_left_hip_roll_joint"/>

    <actuatorfrc actuator="left_hip_yaw" name="env_force_left_hip_yaw_joint"/>

    <actuatorfrc actuator="left_knee" name="env_force_left_knee_joint"/>

    <actuatorfrc actuator="left_ankle_pitch" name="env_force_left_ankle_pitch_joint"/>

    <actuatorfrc actuator="left_ankle_roll" name="env_force_left_ankle_roll_joint"/>

    <actuatorfrc actuator="right_hip_pitch" name="env_force_right_hip_pitch_joint"/>

    <actuatorfrc actuator="right_hip_roll" name="env_force_right_hip_roll_joint"/>

    <actuatorfrc actuator="right_hip_yaw" name="env_force_right_hip_yaw_joint"/>

    <actuatorfrc actuator="right_knee" name="env_force_right_knee_joint"/>

    <actuatorfrc actuator="right_ankle_pitch" name="env_force_right_ankle_pitch_joint"/>

    <actuatorfrc actuator="right_ankle_roll" name="env_force_right_ankle_roll_joint"/>

    <actuatorfrc actuator="waist_yaw" name="env_force_waist_yaw_joint"/>

    <actuatorfrc actuator="waist_roll" name="env_force_waist_roll_joint"/>

    <actuatorfrc actuator="waist_pitch" name="env_force_waist_pitch_joint"/>

    <actuatorfrc actuator="left_shoulder_pitch" name="env_force_left_shoulder_pitch_joint"/>

    <actuatorfrc actuator="left_shoulder_roll" name="env_force_left_shoulder_roll_joint"/>

    <actuatorfrc actuator="left_shoulder_yaw" name="env_force_left_shoulder_yaw_joint"/>

    <actuatorfrc actuator="left_elbow" name="env_force_left_elbow_joint"/>

    <actuatorfrc actuator="left_wrist_roll" name="env_force_left_wrist_roll_joint"/>

    <actuatorfrc actuator="left_wrist_pitch" name="env_force_left_wrist_pitch_joint"/>

    <actuatorfrc actuator="left_wrist_yaw" name="env_force_left_wrist_yaw_joint"/>

    <actuatorfrc actuator="right_shoulder_pitch" name="env_force_right_shoulder_pitch_joint"/>

    <actuatorfrc actuator="right_shoulder_roll" name="env_force_right_shoulder_roll_joint"/>

    <actuatorfrc actuator="right_shoulder_yaw" name="env_force_right_shoulder_yaw_joint"/>

    <actuatorfrc actuator="right_elbow" name="env_force_right_elbow_joint"/>

    <actuatorfrc actuator="right_wrist_roll" name="env_force_right_wrist_roll_joint"/>

    <actuatorfrc actuator="right_wrist_pitch" name="env_force_right_wrist_pitch_joint"/>

    <actuatorfrc actuator="right_wrist_yaw" name="env_force_right_wrist_yaw_joint"/>
  </sensor>
</mujoco>
