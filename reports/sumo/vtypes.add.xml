<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.798 m, RMS speed 0.211 m/s over all;
      constant_5: spacing 0.610 m, speed 0.108 m/s
      constant_10: spacing 0.654 m, speed 0.064 m/s
      constant_20: spacing 0.691 m, speed 0.064 m/s
      constant_30: spacing 2.630 m, speed 0.208 m/s
      stop: spacing 0.182 m, speed 0.079 m/s
      start: spacing 5.231 m, speed 0.561 m/s
      brake_2: spacing 0.830 m, speed 0.300 m/s
      brake_4: spacing 0.556 m, speed 0.291 m/s
      brake_6: spacing 0.403 m, speed 0.233 m/s
      step: spacing 0.458 m, speed 0.069 m/s
      settled gap at 5 m/s: profile 12.12 m, IDM 11.95 m (-1.4 %)
      settled gap at 10 m/s: profile 18.89 m, IDM 19.02 m (+0.7 %)
      settled gap at 20 m/s: profile 35.38 m, IDM 35.40 m (+0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="1.7836" decel="1.4580" emergencyDecel="9.0000" tau="1.4049" minGap="4.9262" maxSpeed="30.6286" delta="4.7926" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.205 m, RMS speed 0.260 m/s over all;
      constant_5: spacing 1.247 m, speed 0.207 m/s
      constant_10: spacing 1.777 m, speed 0.194 m/s
      constant_20: spacing 2.178 m, speed 0.233 m/s
      constant_30: spacing 3.383 m, speed 0.271 m/s
      stop: spacing 0.441 m, speed 0.121 m/s
      start: spacing 4.691 m, speed 0.512 m/s
      brake_2: spacing 1.040 m, speed 0.372 m/s
      brake_4: spacing 0.579 m, speed 0.276 m/s
      brake_6: spacing 0.618 m, speed 0.269 m/s
      step: spacing 0.373 m, speed 0.085 m/s
      settled gap at 5 m/s: profile 14.48 m, IDM 14.35 m (-0.9 %)
      settled gap at 10 m/s: profile 23.33 m, IDM 23.23 m (-0.4 %)
      settled gap at 20 m/s: profile 45.09 m, IDM 45.10 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="1.8539" decel="1.4355" emergencyDecel="9.0000" tau="1.7455" minGap="5.6200" maxSpeed="30.7243" delta="3.8373" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.674 m, RMS speed 0.222 m/s over all;
      constant_5: spacing 0.377 m, speed 0.062 m/s
      constant_10: spacing 0.301 m, speed 0.017 m/s
      constant_20: spacing 0.045 m, speed 0.003 m/s
      constant_30: spacing 0.943 m, speed 0.124 m/s
      stop: spacing 0.100 m, speed 0.055 m/s
      start: spacing 6.021 m, speed 0.681 m/s
      brake_2: spacing 0.898 m, speed 0.282 m/s
      brake_4: spacing 0.761 m, speed 0.319 m/s
      brake_6: spacing 0.469 m, speed 0.270 m/s
      step: spacing 0.685 m, speed 0.075 m/s
      settled gap at 5 m/s: profile 11.24 m, IDM 10.97 m (-2.4 %)
      settled gap at 10 m/s: profile 17.34 m, IDM 17.57 m (+1.4 %)
      settled gap at 20 m/s: profile 32.15 m, IDM 32.17 m (+0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="1.5938" decel="1.2220" emergencyDecel="9.0000" tau="1.3164" minGap="4.3922" maxSpeed="30.6034" delta="5.7145" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODELS@human: personalised, model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.942 m, RMS speed 0.225 m/s over all;
      constant_5: spacing 0.436 m, speed 0.074 m/s
      constant_10: spacing 0.420 m, speed 0.033 m/s
      constant_20: spacing 0.267 m, speed 0.023 m/s
      constant_30: spacing 2.643 m, speed 0.162 m/s
      stop: spacing 0.099 m, speed 0.053 m/s
      start: spacing 6.026 m, speed 0.688 m/s
      brake_2: spacing 0.900 m, speed 0.282 m/s
      brake_4: spacing 0.714 m, speed 0.297 m/s
      brake_6: spacing 0.389 m, speed 0.238 m/s
      step: spacing 0.753 m, speed 0.079 m/s
      settled gap at 5 m/s: profile 11.53 m, IDM 11.23 m (-2.6 %)
      settled gap at 10 m/s: profile 17.85 m, IDM 18.08 m (+1.3 %)
      settled gap at 20 m/s: profile 33.22 m, IDM 33.25 m (+0.1 %)
      settled gap at 30 m/s: profile 105.33 m, IDM 105.57 m (+0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODELS@human" carFollowModel="IDM" accel="1.5699" decel="1.3889" emergencyDecel="9.0000" tau="1.3669" minGap="4.3938" maxSpeed="30.6085" delta="5.6761" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for BMW_I3@ACC-S: personalised, model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.110 m, RMS speed 0.164 m/s over all;
      constant_5: spacing 0.263 m, speed 0.046 m/s
      constant_10: spacing 0.189 m, speed 0.017 m/s
      constant_20: spacing 0.501 m, speed 0.044 m/s
      constant_30: spacing 0.724 m, speed 0.110 m/s
      stop: spacing 0.099 m, speed 0.054 m/s
      start: spacing 3.818 m, speed 0.427 m/s
      brake_2: spacing 0.674 m, speed 0.238 m/s
      brake_4: spacing 0.727 m, speed 0.282 m/s
      brake_6: spacing 0.561 m, speed 0.275 m/s
      step: spacing 0.509 m, speed 0.062 m/s
      settled gap at 5 m/s: profile 10.72 m, IDM 10.53 m (-1.7 %)
      settled gap at 10 m/s: profile 16.23 m, IDM 16.47 m (+1.5 %)
      settled gap at 20 m/s: profile 29.64 m, IDM 29.65 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="BMW_I3@ACC-S" carFollowModel="IDM" accel="1.9558" decel="1.2577" emergencyDecel="9.0000" tau="1.1853" minGap="4.6022" maxSpeed="30.7359" delta="5.6466" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.961 m, RMS speed 0.336 m/s over all;
      constant_5: spacing 1.772 m, speed 0.289 m/s
      constant_10: spacing 2.832 m, speed 0.312 m/s
      constant_20: spacing 3.356 m, speed 0.375 m/s
      constant_30: spacing 5.038 m, speed 0.363 m/s
      stop: spacing 0.693 m, speed 0.149 m/s
      start: spacing 4.104 m, speed 0.503 m/s
      brake_2: spacing 1.301 m, speed 0.396 m/s
      brake_4: spacing 0.923 m, speed 0.367 m/s
      brake_6: spacing 1.048 m, speed 0.373 m/s
      step: spacing 0.498 m, speed 0.109 m/s
      settled gap at 5 m/s: profile 17.01 m, IDM 16.78 m (-1.4 %)
      settled gap at 10 m/s: profile 28.02 m, IDM 27.76 m (-0.9 %)
      settled gap at 20 m/s: profile 55.15 m, IDM 55.15 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="1.8062" decel="1.2712" emergencyDecel="9.0000" tau="2.1544" minGap="5.9927" maxSpeed="30.6459" delta="3.6798" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261223232235-e847f7b9.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.900 m, RMS speed 0.223 m/s over all;
      constant_5: spacing 0.794 m, speed 0.139 m/s
      constant_10: spacing 0.970 m, speed 0.101 m/s
      constant_20: spacing 1.123 m, speed 0.111 m/s
      constant_30: spacing 2.824 m, speed 0.226 m/s
      stop: spacing 0.234 m, speed 0.091 m/s
      start: spacing 5.189 m, speed 0.558 m/s
      brake_2: spacing 0.881 m, speed 0.326 m/s
      brake_4: spacing 0.503 m, speed 0.271 m/s
      brake_6: spacing 0.423 m, speed 0.229 m/s
      step: spacing 0.430 m, speed 0.073 m/s
      settled gap at 5 m/s: profile 12.83 m, IDM 12.66 m (-1.3 %)
      settled gap at 10 m/s: profile 20.11 m, IDM 20.19 m (+0.4 %)
      settled gap at 20 m/s: profile 37.92 m, IDM 37.94 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="1.7959" decel="1.5069" emergencyDecel="9.0000" tau="1.4912" minGap="5.2066" maxSpeed="30.6674" delta="4.4760" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
