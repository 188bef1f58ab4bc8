<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261215070649-89578852.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.841 m, RMS speed 0.233 m/s over all;
      constant_5: spacing 0.632 m, speed 0.095 m/s
      constant_10: spacing 0.694 m, speed 0.061 m/s
      constant_20: spacing 0.757 m, speed 0.056 m/s
      constant_30: spacing 3.474 m, speed 0.203 m/s
      stop: spacing 0.215 m, speed 0.085 m/s
      start: spacing 4.053 m, speed 0.448 m/s
      brake_2: spacing 0.920 m, speed 0.383 m/s
      brake_4: spacing 0.927 m, speed 0.454 m/s
      brake_6: spacing 1.005 m, speed 0.474 m/s
      step: spacing 0.641 m, speed 0.099 m/s
      settled gap at 5 m/s: profile 12.12 m, IDM 11.97 m (-1.2 %)
      settled gap at 10 m/s: profile 18.87 m, IDM 19.00 m (+0.7 %)
      settled gap at 20 m/s: profile 35.40 m, IDM 35.40 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="1.9641" decel="1.3222" emergencyDecel="9.0000" tau="1.3970" minGap="4.9858" maxSpeed="30.5646" delta="4.7213" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261215070649-89578852.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.058 m, RMS speed 0.283 m/s over all;
      constant_5: spacing 1.365 m, speed 0.210 m/s
      constant_10: spacing 2.071 m, speed 0.222 m/s
      constant_20: spacing 3.346 m, speed 0.278 m/s
      constant_30: spacing 1.362 m, speed 0.095 m/s
      stop: spacing 0.670 m, speed 0.155 m/s
      start: spacing 3.735 m, speed 0.360 m/s
      brake_2: spacing 1.105 m, speed 0.449 m/s
      brake_4: spacing 1.168 m, speed 0.519 m/s
      brake_6: spacing 1.489 m, speed 0.541 m/s
      step: spacing 0.625 m, speed 0.125 m/s
      settled gap at 5 m/s: profile 14.50 m, IDM 14.38 m (-0.8 %)
      settled gap at 10 m/s: profile 23.28 m, IDM 23.21 m (-0.3 %)
      settled gap at 20 m/s: profile 45.15 m, IDM 45.07 m (-0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="2.6840" decel="2.4369" emergencyDecel="9.0000" tau="1.7314" minGap="5.7148" maxSpeed="30.9511" delta="3.7008" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261215070649-89578852.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.021 m, RMS speed 0.243 m/s over all;
      constant_5: spacing 0.563 m, speed 0.085 m/s
      constant_10: spacing 0.659 m, speed 0.054 m/s
      constant_20: spacing 0.662 m, speed 0.048 m/s
      constant_30: spacing 3.711 m, speed 0.215 m/s
      stop: spacing 0.186 m, speed 0.079 m/s
      start: spacing 4.813 m, speed 0.530 m/s
      brake_2: spacing 0.946 m, speed 0.383 m/s
      brake_4: spacing 0.904 m, speed 0.447 m/s
      brake_6: spacing 0.974 m, speed 0.467 m/s
      step: spacing 0.755 m, speed 0.101 m/s
      settled gap at 5 m/s: profile 11.98 m, IDM 11.78 m (-1.7 %)
      settled gap at 10 m/s: profile 18.66 m, IDM 18.84 m (+1.0 %)
      settled gap at 20 m/s: profile 35.00 m, IDM 35.01 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="1.8212" decel="1.2680" emergencyDecel="9.0000" tau="1.4072" minGap="4.7393" maxSpeed="30.4842" delta="5.0779" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for BMW_I3@ACC-S: personalised, model lstm_idm-20261215070649-89578852.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.740 m, RMS speed 0.210 m/s over all;
      constant_5: spacing 0.462 m, speed 0.072 m/s
      constant_10: spacing 0.375 m, speed 0.028 m/s
      constant_20: spacing 0.194 m, speed 0.015 m/s
      constant_30: spacing 3.567 m, speed 0.170 m/s
      stop: spacing 0.177 m, speed 0.077 m/s
      start: spacing 3.513 m, speed 0.398 m/s
      brake_2: spacing 0.846 m, speed 0.353 m/s
      brake_4: spacing 0.877 m, speed 0.424 m/s
      brake_6: spacing 1.000 m, speed 0.454 m/s
      step: spacing 0.591 m, speed 0.084 m/s
      settled gap at 5 m/s: profile 11.51 m, IDM 11.34 m (-1.5 %)
      settled gap at 10 m/s: profile 17.72 m, IDM 17.90 m (+1.0 %)
      settled gap at 20 m/s: profile 32.85 m, IDM 32.86 m (+0.0 %)
      settled gap at 30 m/s: profile 105.54 m, IDM 105.83 m (+0.3 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="BMW_I3@ACC-S" carFollowModel="IDM" accel="2.0311" decel="1.3327" emergencyDecel="9.0000" tau="1.3057" minGap="4.8092" maxSpeed="30.6763" delta="5.0703" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261215070649-89578852.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.969 m, RMS speed 0.328 m/s over all;
      constant_5: spacing 1.621 m, speed 0.225 m/s
      constant_10: spacing 2.601 m, speed 0.249 m/s
      constant_20: spacing 3.767 m, speed 0.281 m/s
      constant_30: spacing 4.654 m, speed 0.262 m/s
      stop: spacing 0.645 m, speed 0.140 m/s
      start: spacing 4.462 m, speed 0.448 m/s
      brake_2: spacing 1.490 m, speed 0.536 m/s
      brake_4: spacing 1.539 m, speed 0.578 m/s
      brake_6: spacing 1.711 m, speed 0.571 m/s
      step: spacing 0.864 m, speed 0.156 m/s
      settled gap at 5 m/s: profile 15.81 m, IDM 15.66 m (-0.9 %)
      settled gap at 10 m/s: profile 25.68 m, IDM 25.55 m (-0.5 %)
      settled gap at 20 m/s: profile 50.24 m, IDM 50.18 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="2.0893" decel="1.2905" emergencyDecel="9.0000" tau="1.9404" minGap="5.9466" maxSpeed="30.6248" delta="3.7248" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261215070649-89578852.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.092 m, RMS speed 0.254 m/s over all;
      constant_5: spacing 0.867 m, speed 0.129 m/s
      constant_10: spacing 1.112 m, speed 0.104 m/s
      constant_20: spacing 1.462 m, speed 0.109 m/s
      constant_30: spacing 3.718 m, speed 0.217 m/s
      stop: spacing 0.290 m, speed 0.098 m/s
      start: spacing 4.527 m, speed 0.483 m/s
      brake_2: spacing 0.969 m, speed 0.409 m/s
      brake_4: spacing 0.974 m, speed 0.481 m/s
      brake_6: spacing 1.044 m, speed 0.493 m/s
      step: spacing 0.702 m, speed 0.114 m/s
      settled gap at 5 m/s: profile 12.95 m, IDM 12.82 m (-1.0 %)
      settled gap at 10 m/s: profile 20.34 m, IDM 20.41 m (+0.4 %)
      settled gap at 20 m/s: profile 38.57 m, IDM 38.56 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="1.9701" decel="1.4157" emergencyDecel="9.0000" tau="1.5037" minGap="5.2957" maxSpeed="30.6126" delta="4.3270" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
