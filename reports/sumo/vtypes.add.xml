<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.106 m, RMS speed 0.228 m/s over all;
      constant_5: spacing 0.544 m, speed 0.093 m/s
      constant_10: spacing 0.609 m, speed 0.066 m/s
      constant_20: spacing 0.638 m, speed 0.063 m/s
      constant_30: spacing 1.781 m, speed 0.152 m/s
      stop: spacing 0.135 m, speed 0.081 m/s
      start: spacing 2.360 m, speed 0.334 m/s
      brake_2: spacing 1.062 m, speed 0.422 m/s
      brake_4: spacing 0.843 m, speed 0.496 m/s
      brake_6: spacing 0.874 m, speed 0.523 m/s
      step: spacing 0.800 m, speed 0.132 m/s
      settled gap at 5 m/s: profile 12.28 m, IDM 12.22 m (-0.5 %)
      settled gap at 10 m/s: profile 19.10 m, IDM 19.10 m (+0.0 %)
      settled gap at 20 m/s: profile 35.67 m, IDM 35.65 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="2.0547" decel="1.0429" emergencyDecel="9.0000" tau="1.3597" minGap="5.4225" maxSpeed="30.8014" delta="4.2021" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.920 m, RMS speed 0.317 m/s over all;
      constant_5: spacing 0.714 m, speed 0.166 m/s
      constant_10: spacing 1.875 m, speed 0.192 m/s
      constant_20: spacing 1.773 m, speed 0.207 m/s
      constant_30: spacing 3.657 m, speed 0.262 m/s
      stop: spacing 0.378 m, speed 0.144 m/s
      start: spacing 1.204 m, speed 0.271 m/s
      brake_2: spacing 1.737 m, speed 0.624 m/s
      brake_4: spacing 1.366 m, speed 0.637 m/s
      brake_6: spacing 1.397 m, speed 0.656 m/s
      step: spacing 0.799 m, speed 0.154 m/s
      settled gap at 5 m/s: profile 14.94 m, IDM 14.82 m (-0.8 %)
      settled gap at 10 m/s: profile 24.02 m, IDM 23.95 m (-0.3 %)
      settled gap at 20 m/s: profile 46.44 m, IDM 46.38 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="2.1403" decel="0.6970" emergencyDecel="9.0000" tau="1.7969" minGap="5.8300" maxSpeed="30.5511" delta="3.9273" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.273 m, RMS speed 0.212 m/s over all;
      constant_5: spacing 0.304 m, speed 0.050 m/s
      constant_10: spacing 0.125 m, speed 0.006 m/s
      constant_20: spacing 0.099 m, speed 0.009 m/s
      constant_30: spacing 2.004 m, speed 0.128 m/s
      stop: spacing 0.099 m, speed 0.053 m/s
      start: spacing 3.425 m, speed 0.450 m/s
      brake_2: spacing 0.964 m, speed 0.362 m/s
      brake_4: spacing 0.719 m, speed 0.422 m/s
      brake_6: spacing 0.736 m, speed 0.449 m/s
      step: spacing 0.979 m, speed 0.131 m/s
      settled gap at 5 m/s: profile 11.13 m, IDM 10.98 m (-1.3 %)
      settled gap at 10 m/s: profile 17.07 m, IDM 17.19 m (+0.7 %)
      settled gap at 20 m/s: profile 31.46 m, IDM 31.46 m (+0.0 %)
      settled gap at 30 m/s: profile 97.88 m, IDM 98.08 m (+0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="1.8369" decel="1.1009" emergencyDecel="9.0000" tau="1.2335" minGap="4.8158" maxSpeed="30.8166" delta="4.8702" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODELS@human: personalised, model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.302 m, RMS speed 0.231 m/s over all;
      constant_5: spacing 0.436 m, speed 0.075 m/s
      constant_10: spacing 0.487 m, speed 0.051 m/s
      constant_20: spacing 0.442 m, speed 0.044 m/s
      constant_30: spacing 1.928 m, speed 0.151 m/s
      stop: spacing 0.113 m, speed 0.060 m/s
      start: spacing 3.425 m, speed 0.463 m/s
      brake_2: spacing 1.068 m, speed 0.403 m/s
      brake_4: spacing 0.758 m, speed 0.457 m/s
      brake_6: spacing 0.753 m, speed 0.478 m/s
      step: spacing 1.149 m, speed 0.148 m/s
      settled gap at 5 m/s: profile 11.98 m, IDM 11.81 m (-1.4 %)
      settled gap at 10 m/s: profile 18.58 m, IDM 18.67 m (+0.5 %)
      settled gap at 20 m/s: profile 34.59 m, IDM 34.59 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODELS@human" carFollowModel="IDM" accel="1.7758" decel="1.1427" emergencyDecel="9.0000" tau="1.3634" minGap="4.9913" maxSpeed="30.7037" delta="4.7565" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for BMW_I3@ACC-S: personalised, model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 0.964 m, RMS speed 0.194 m/s over all;
      constant_5: spacing 0.368 m, speed 0.060 m/s
      constant_10: spacing 0.032 m, speed 0.001 m/s
      constant_20: spacing 0.195 m, speed 0.018 m/s
      constant_30: spacing 1.652 m, speed 0.119 m/s
      stop: spacing 0.104 m, speed 0.067 m/s
      start: spacing 2.270 m, speed 0.300 m/s
      brake_2: spacing 0.856 m, speed 0.347 m/s
      brake_4: spacing 0.727 m, speed 0.430 m/s
      brake_6: spacing 0.784 m, speed 0.466 m/s
      step: spacing 0.606 m, speed 0.111 m/s
      settled gap at 5 m/s: profile 11.19 m, IDM 11.16 m (-0.3 %)
      settled gap at 10 m/s: profile 16.97 m, IDM 17.01 m (+0.2 %)
      settled gap at 20 m/s: profile 30.99 m, IDM 30.98 m (-0.0 %)
      settled gap at 30 m/s: profile 96.29 m, IDM 96.45 m (+0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="BMW_I3@ACC-S" carFollowModel="IDM" accel="2.2751" decel="1.0829" emergencyDecel="9.0000" tau="1.1564" minGap="5.3793" maxSpeed="30.9518" delta="4.2934" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.504 m, RMS speed 0.363 m/s over all;
      constant_5: spacing 0.896 m, speed 0.218 m/s
      constant_10: spacing 2.719 m, speed 0.290 m/s
      constant_20: spacing 2.376 m, speed 0.317 m/s
      constant_30: spacing 4.708 m, speed 0.328 m/s
      stop: spacing 0.457 m, speed 0.161 m/s
      start: spacing 1.652 m, speed 0.323 m/s
      brake_2: spacing 1.831 m, speed 0.614 m/s
      brake_4: spacing 1.516 m, speed 0.673 m/s
      brake_6: spacing 1.526 m, speed 0.679 m/s
      step: spacing 1.185 m, speed 0.184 m/s
      settled gap at 5 m/s: profile 17.11 m, IDM 16.93 m (-1.1 %)
      settled gap at 10 m/s: profile 28.07 m, IDM 27.90 m (-0.6 %)
      settled gap at 20 m/s: profile 54.93 m, IDM 54.87 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="2.0199" decel="0.7126" emergencyDecel="9.0000" tau="2.1579" minGap="6.1363" maxSpeed="30.4668" delta="3.9053" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261215134159-cedfad17.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.230 m, RMS speed 0.248 m/s over all;
      constant_5: spacing 0.520 m, speed 0.123 m/s
      constant_10: spacing 0.935 m, speed 0.101 m/s
      constant_20: spacing 1.011 m, speed 0.102 m/s
      constant_30: spacing 2.020 m, speed 0.169 m/s
      stop: spacing 0.161 m, speed 0.091 m/s
      start: spacing 2.193 m, speed 0.336 m/s
      brake_2: spacing 1.167 m, speed 0.460 m/s
      brake_4: spacing 0.923 m, speed 0.531 m/s
      brake_6: spacing 0.948 m, speed 0.551 m/s
      step: spacing 0.859 m, speed 0.139 m/s
      settled gap at 5 m/s: profile 13.02 m, IDM 12.94 m (-0.6 %)
      settled gap at 10 m/s: profile 20.31 m, IDM 20.30 m (-0.1 %)
      settled gap at 20 m/s: profile 38.10 m, IDM 38.08 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="2.0450" decel="1.0099" emergencyDecel="9.0000" tau="1.4520" minGap="5.6810" maxSpeed="30.7733" delta="4.1326" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
