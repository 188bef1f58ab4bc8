<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261214183344-b67267ac.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.077 m, RMS speed 0.213 m/s over all;
      constant_5: spacing 0.365 m, speed 0.082 m/s
      constant_10: spacing 0.452 m, speed 0.057 m/s
      constant_20: spacing 0.507 m, speed 0.057 m/s
      constant_30: spacing 5.160 m, speed 0.319 m/s
      stop: spacing 0.142 m, speed 0.083 m/s
      start: spacing 0.663 m, speed 0.165 m/s
      brake_2: spacing 0.885 m, speed 0.329 m/s
      brake_4: spacing 0.699 m, speed 0.413 m/s
      brake_6: spacing 0.715 m, speed 0.448 m/s
      step: spacing 0.237 m, speed 0.059 m/s
      settled gap at 5 m/s: profile 11.95 m, IDM 11.82 m (-1.1 %)
      settled gap at 10 m/s: profile 18.82 m, IDM 18.93 m (+0.6 %)
      settled gap at 20 m/s: profile 35.18 m, IDM 35.12 m (-0.2 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="2.7629" decel="1.4699" emergencyDecel="9.0000" tau="1.4116" minGap="4.7585" maxSpeed="33.0169" delta="4.2717" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261214183344-b67267ac.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 3.316 m, RMS speed 0.344 m/s over all;
      constant_5: spacing 0.767 m, speed 0.159 m/s
      constant_10: spacing 1.333 m, speed 0.183 m/s
      constant_20: spacing 2.097 m, speed 0.223 m/s
      constant_30: spacing 7.822 m, speed 0.489 m/s
      stop: spacing 0.395 m, speed 0.098 m/s
      start: spacing 1.782 m, speed 0.298 m/s
      brake_2: spacing 1.689 m, speed 0.549 m/s
      brake_4: spacing 1.220 m, speed 0.623 m/s
      brake_6: spacing 1.110 m, speed 0.637 m/s
      step: spacing 0.397 m, speed 0.059 m/s
      settled gap at 5 m/s: profile 14.83 m, IDM 14.66 m (-1.2 %)
      settled gap at 10 m/s: profile 24.37 m, IDM 24.16 m (-0.9 %)
      settled gap at 20 m/s: profile 47.02 m, IDM 46.87 m (-0.3 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="2.7524" decel="1.1566" emergencyDecel="9.0000" tau="1.8537" minGap="5.3765" maxSpeed="34.4918" delta="3.1488" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261214183344-b67267ac.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.698 m, RMS speed 0.182 m/s over all;
      constant_5: spacing 0.260 m, speed 0.056 m/s
      constant_10: spacing 0.269 m, speed 0.022 m/s
      constant_20: spacing 0.074 m, speed 0.009 m/s
      constant_30: spacing 4.184 m, speed 0.258 m/s
      stop: spacing 0.140 m, speed 0.076 m/s
      start: spacing 1.135 m, speed 0.195 m/s
      brake_2: spacing 0.747 m, speed 0.281 m/s
      brake_4: spacing 0.609 m, speed 0.359 m/s
      brake_6: spacing 0.645 m, speed 0.398 m/s
      step: spacing 0.345 m, speed 0.053 m/s
      settled gap at 5 m/s: profile 11.25 m, IDM 11.09 m (-1.4 %)
      settled gap at 10 m/s: profile 17.53 m, IDM 17.73 m (+1.1 %)
      settled gap at 20 m/s: profile 32.52 m, IDM 32.48 m (-0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="2.5636" decel="1.5216" emergencyDecel="9.0000" tau="1.3219" minGap="4.4780" maxSpeed="32.5899" delta="4.8423" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261214183344-b67267ac.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 3.774 m, RMS speed 0.390 m/s over all;
      constant_5: spacing 0.915 m, speed 0.186 m/s
      constant_10: spacing 1.683 m, speed 0.234 m/s
      constant_20: spacing 2.677 m, speed 0.285 m/s
      constant_30: spacing 8.757 m, speed 0.551 m/s
      stop: spacing 0.487 m, speed 0.107 m/s
      start: spacing 2.210 m, speed 0.372 m/s
      brake_2: spacing 2.036 m, speed 0.618 m/s
      brake_4: spacing 1.407 m, speed 0.670 m/s
      brake_6: spacing 1.248 m, speed 0.674 m/s
      step: spacing 0.333 m, speed 0.100 m/s
      settled gap at 5 m/s: profile 16.32 m, IDM 16.07 m (-1.6 %)
      settled gap at 10 m/s: profile 27.16 m, IDM 26.81 m (-1.3 %)
      settled gap at 20 m/s: profile 52.84 m, IDM 52.64 m (-0.4 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="2.5583" decel="1.1362" emergencyDecel="9.0000" tau="2.0899" minGap="5.5989" maxSpeed="34.6305" delta="3.0311" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261214183344-b67267ac.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.706 m, RMS speed 0.275 m/s over all;
      constant_5: spacing 0.568 m, speed 0.125 m/s
      constant_10: spacing 0.875 m, speed 0.122 m/s
      constant_20: spacing 1.293 m, speed 0.144 m/s
      constant_30: spacing 6.590 m, speed 0.411 m/s
      stop: spacing 0.159 m, speed 0.094 m/s
      start: spacing 0.888 m, speed 0.205 m/s
      brake_2: spacing 1.226 m, speed 0.429 m/s
      brake_4: spacing 0.890 m, speed 0.509 m/s
      brake_6: spacing 0.841 m, speed 0.533 m/s
      step: spacing 0.247 m, speed 0.034 m/s
      settled gap at 5 m/s: profile 13.33 m, IDM 13.20 m (-1.0 %)
      settled gap at 10 m/s: profile 21.38 m, IDM 21.35 m (-0.1 %)
      settled gap at 20 m/s: profile 40.51 m, IDM 40.40 m (-0.3 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="2.7913" decel="1.3733" emergencyDecel="9.0000" tau="1.6050" minGap="5.1707" maxSpeed="33.7167" delta="3.6454" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
