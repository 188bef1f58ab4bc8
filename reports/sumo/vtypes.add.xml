<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.451 m, RMS speed 0.228 m/s over all;
      constant_5: spacing 0.636 m, speed 0.096 m/s
      constant_10: spacing 0.705 m, speed 0.062 m/s
      constant_20: spacing 0.734 m, speed 0.060 m/s
      constant_30: spacing 2.144 m, speed 0.140 m/s
      stop: spacing 0.190 m, speed 0.080 m/s
      start: spacing 3.779 m, speed 0.416 m/s
      brake_2: spacing 0.990 m, speed 0.404 m/s
      brake_4: spacing 0.932 m, speed 0.470 m/s
      brake_6: spacing 1.073 m, speed 0.496 m/s
      step: spacing 0.647 m, speed 0.098 m/s
      settled gap at 5 m/s: profile 12.13 m, IDM 11.98 m (-1.3 %)
      settled gap at 10 m/s: profile 18.89 m, IDM 19.04 m (+0.8 %)
      settled gap at 20 m/s: profile 35.48 m, IDM 35.46 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="2.0426" decel="1.3182" emergencyDecel="9.0000" tau="1.4038" minGap="4.9572" maxSpeed="30.6666" delta="4.7292" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.042 m, RMS speed 0.310 m/s over all;
      constant_5: spacing 1.426 m, speed 0.201 m/s
      constant_10: spacing 2.172 m, speed 0.212 m/s
      constant_20: spacing 2.818 m, speed 0.248 m/s
      constant_30: spacing 2.341 m, speed 0.142 m/s
      stop: spacing 0.575 m, speed 0.125 m/s
      start: spacing 2.693 m, speed 0.301 m/s
      brake_2: spacing 1.562 m, speed 0.567 m/s
      brake_4: spacing 1.752 m, speed 0.639 m/s
      brake_6: spacing 1.985 m, speed 0.653 m/s
      step: spacing 0.789 m, speed 0.155 m/s
      settled gap at 5 m/s: profile 14.94 m, IDM 14.83 m (-0.8 %)
      settled gap at 10 m/s: profile 24.19 m, IDM 24.10 m (-0.4 %)
      settled gap at 20 m/s: profile 47.40 m, IDM 47.32 m (-0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="2.4410" decel="1.2114" emergencyDecel="9.0000" tau="1.8146" minGap="5.7413" maxSpeed="30.8089" delta="3.6032" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.714 m, RMS speed 0.241 m/s over all;
      constant_5: spacing 0.537 m, speed 0.081 m/s
      constant_10: spacing 0.655 m, speed 0.053 m/s
      constant_20: spacing 0.604 m, speed 0.048 m/s
      constant_30: spacing 2.584 m, speed 0.162 m/s
      stop: spacing 0.153 m, speed 0.071 m/s
      start: spacing 4.719 m, speed 0.525 m/s
      brake_2: spacing 1.038 m, speed 0.404 m/s
      brake_4: spacing 0.908 m, speed 0.462 m/s
      brake_6: spacing 1.019 m, speed 0.483 m/s
      step: spacing 0.818 m, speed 0.101 m/s
      settled gap at 5 m/s: profile 11.92 m, IDM 11.68 m (-2.0 %)
      settled gap at 10 m/s: profile 18.59 m, IDM 18.81 m (+1.2 %)
      settled gap at 20 m/s: profile 34.90 m, IDM 34.90 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="1.8213" decel="1.2314" emergencyDecel="9.0000" tau="1.4195" minGap="4.5861" maxSpeed="30.5348" delta="5.2788" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODELS@human: personalised, model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.179 m, RMS speed 0.253 m/s over all;
      constant_5: spacing 0.410 m, speed 0.046 m/s
      constant_10: spacing 0.450 m, speed 0.024 m/s
      constant_20: spacing 0.090 m, speed 0.006 m/s
      constant_30: spacing 3.921 m, speed 0.189 m/s
      stop: spacing 0.113 m, speed 0.049 m/s
      start: spacing 5.500 m, speed 0.661 m/s
      brake_2: spacing 1.062 m, speed 0.376 m/s
      brake_4: spacing 0.813 m, speed 0.426 m/s
      brake_6: spacing 0.869 m, speed 0.441 m/s
      step: spacing 1.185 m, speed 0.104 m/s
      settled gap at 5 m/s: profile 11.32 m, IDM 10.85 m (-4.2 %)
      settled gap at 10 m/s: profile 17.45 m, IDM 17.82 m (+2.1 %)
      settled gap at 20 m/s: profile 32.36 m, IDM 32.39 m (+0.1 %)
      settled gap at 30 m/s: profile 103.24 m, IDM 103.56 m (+0.3 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODELS@human" carFollowModel="IDM" accel="1.5780" decel="1.1829" emergencyDecel="9.0000" tau="1.3932" minGap="3.8814" maxSpeed="30.3380" delta="7.7637" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for BMW_I3@ACC-S: personalised, model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.265 m, RMS speed 0.197 m/s over all;
      constant_5: spacing 0.410 m, speed 0.065 m/s
      constant_10: spacing 0.286 m, speed 0.017 m/s
      constant_20: spacing 0.016 m, speed 0.001 m/s
      constant_30: spacing 2.144 m, speed 0.119 m/s
      stop: spacing 0.153 m, speed 0.072 m/s
      start: spacing 3.183 m, speed 0.354 m/s
      brake_2: spacing 0.841 m, speed 0.350 m/s
      brake_4: spacing 0.862 m, speed 0.424 m/s
      brake_6: spacing 1.008 m, speed 0.455 m/s
      step: spacing 0.596 m, speed 0.079 m/s
      settled gap at 5 m/s: profile 11.30 m, IDM 11.12 m (-1.6 %)
      settled gap at 10 m/s: profile 17.31 m, IDM 17.53 m (+1.2 %)
      settled gap at 20 m/s: profile 31.93 m, IDM 31.93 m (-0.0 %)
      settled gap at 30 m/s: profile 101.67 m, IDM 101.86 m (+0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="BMW_I3@ACC-S" carFollowModel="IDM" accel="2.1598" decel="1.3674" emergencyDecel="9.0000" tau="1.2766" minGap="4.7374" maxSpeed="30.7108" delta="5.3382" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.608 m, RMS speed 0.366 m/s over all;
      constant_5: spacing 1.815 m, speed 0.251 m/s
      constant_10: spacing 3.021 m, speed 0.295 m/s
      constant_20: spacing 2.888 m, speed 0.350 m/s
      constant_30: spacing 3.660 m, speed 0.203 m/s
      stop: spacing 0.691 m, speed 0.139 m/s
      start: spacing 3.284 m, speed 0.371 m/s
      brake_2: spacing 1.898 m, speed 0.643 m/s
      brake_4: spacing 2.024 m, speed 0.692 m/s
      brake_6: spacing 2.227 m, speed 0.687 m/s
      step: spacing 1.209 m, speed 0.188 m/s
      settled gap at 5 m/s: profile 16.89 m, IDM 16.71 m (-1.1 %)
      settled gap at 10 m/s: profile 27.81 m, IDM 27.61 m (-0.7 %)
      settled gap at 20 m/s: profile 55.23 m, IDM 55.15 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="2.2103" decel="1.1224" emergencyDecel="9.0000" tau="2.1278" minGap="6.0569" maxSpeed="30.7432" delta="3.4904" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261215101537-e58ad3bb.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.708 m, RMS speed 0.255 m/s over all;
      constant_5: spacing 0.909 m, speed 0.134 m/s
      constant_10: spacing 1.176 m, speed 0.111 m/s
      constant_20: spacing 1.468 m, speed 0.121 m/s
      constant_30: spacing 2.418 m, speed 0.153 m/s
      stop: spacing 0.247 m, speed 0.089 m/s
      start: spacing 3.995 m, speed 0.435 m/s
      brake_2: spacing 1.128 m, speed 0.453 m/s
      brake_4: spacing 1.039 m, speed 0.515 m/s
      brake_6: spacing 1.194 m, speed 0.537 m/s
      step: spacing 0.732 m, speed 0.120 m/s
      settled gap at 5 m/s: profile 13.12 m, IDM 12.99 m (-1.0 %)
      settled gap at 10 m/s: profile 20.66 m, IDM 20.73 m (+0.3 %)
      settled gap at 20 m/s: profile 39.31 m, IDM 39.29 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="2.0330" decel="1.2969" emergencyDecel="9.0000" tau="1.5297" minGap="5.3376" maxSpeed="30.7086" delta="4.2214" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
