<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.687 m, RMS speed 0.226 m/s over all;
      constant_5: spacing 0.572 m, speed 0.100 m/s
      constant_10: spacing 0.664 m, speed 0.062 m/s
      constant_20: spacing 0.614 m, speed 0.060 m/s
      constant_30: spacing 1.551 m, speed 0.178 m/s
      stop: spacing 0.138 m, speed 0.069 m/s
      start: spacing 5.631 m, speed 0.645 m/s
      brake_2: spacing 0.946 m, speed 0.332 m/s
      brake_4: spacing 0.619 m, speed 0.298 m/s
      brake_6: spacing 0.485 m, speed 0.251 m/s
      step: spacing 0.571 m, speed 0.074 m/s
      settled gap at 5 m/s: profile 12.14 m, IDM 11.91 m (-1.9 %)
      settled gap at 10 m/s: profile 18.93 m, IDM 19.11 m (+1.0 %)
      settled gap at 20 m/s: profile 35.45 m, IDM 35.45 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="1.6479" decel="1.2549" emergencyDecel="9.0000" tau="1.4344" minGap="4.7347" maxSpeed="30.7201" delta="5.1159" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.835 m, RMS speed 0.258 m/s over all;
      constant_5: spacing 1.181 m, speed 0.194 m/s
      constant_10: spacing 1.692 m, speed 0.179 m/s
      constant_20: spacing 1.851 m, speed 0.203 m/s
      constant_30: spacing 1.810 m, speed 0.231 m/s
      stop: spacing 0.356 m, speed 0.106 m/s
      start: spacing 4.720 m, speed 0.566 m/s
      brake_2: spacing 1.164 m, speed 0.381 m/s
      brake_4: spacing 0.664 m, speed 0.306 m/s
      brake_6: spacing 0.639 m, speed 0.293 m/s
      step: spacing 0.324 m, speed 0.078 m/s
      settled gap at 5 m/s: profile 14.52 m, IDM 14.35 m (-1.2 %)
      settled gap at 10 m/s: profile 23.42 m, IDM 23.32 m (-0.4 %)
      settled gap at 20 m/s: profile 45.27 m, IDM 45.27 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="1.6741" decel="1.1686" emergencyDecel="9.0000" tau="1.7664" minGap="5.5109" maxSpeed="30.7714" delta="3.8995" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.774 m, RMS speed 0.249 m/s over all;
      constant_5: spacing 0.352 m, speed 0.043 m/s
      constant_10: spacing 0.272 m, speed 0.006 m/s
      constant_20: spacing 0.200 m, speed 0.016 m/s
      constant_30: spacing 1.012 m, speed 0.123 m/s
      stop: spacing 0.122 m, speed 0.047 m/s
      start: spacing 6.349 m, speed 0.789 m/s
      brake_2: spacing 0.947 m, speed 0.298 m/s
      brake_4: spacing 0.786 m, speed 0.339 m/s
      brake_6: spacing 0.645 m, speed 0.302 m/s
      step: spacing 0.934 m, speed 0.091 m/s
      settled gap at 5 m/s: profile 10.97 m, IDM 10.60 m (-3.4 %)
      settled gap at 10 m/s: profile 16.81 m, IDM 17.13 m (+1.9 %)
      settled gap at 20 m/s: profile 31.01 m, IDM 31.03 m (+0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="1.4469" decel="1.0130" emergencyDecel="9.0000" tau="1.3055" minGap="4.0679" maxSpeed="30.5274" delta="6.8969" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODELS@human: personalised, model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.493 m, RMS speed 0.240 m/s over all;
      constant_5: spacing 0.423 m, speed 0.062 m/s
      constant_10: spacing 0.383 m, speed 0.024 m/s
      constant_20: spacing 0.098 m, speed 0.009 m/s
      constant_30: spacing 1.192 m, speed 0.134 m/s
      stop: spacing 0.103 m, speed 0.053 m/s
      start: spacing 5.085 m, speed 0.773 m/s
      brake_2: spacing 1.156 m, speed 0.326 m/s
      brake_4: spacing 0.517 m, speed 0.250 m/s
      brake_6: spacing 0.361 m, speed 0.225 m/s
      step: spacing 1.012 m, speed 0.093 m/s
      settled gap at 5 m/s: profile 11.35 m, IDM 10.95 m (-3.5 %)
      settled gap at 10 m/s: profile 17.51 m, IDM 17.81 m (+1.7 %)
      settled gap at 20 m/s: profile 32.46 m, IDM 32.48 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODELS@human" carFollowModel="IDM" accel="1.4835" decel="1.4134" emergencyDecel="9.0000" tau="1.3699" minGap="4.1016" maxSpeed="30.5644" delta="6.6568" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for BMW_I3@ACC-S: personalised, model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 0.989 m, RMS speed 0.154 m/s over all;
      constant_5: spacing 0.307 m, speed 0.053 m/s
      constant_10: spacing 0.224 m, speed 0.008 m/s
      constant_20: spacing 0.317 m, speed 0.035 m/s
      constant_30: spacing 0.784 m, speed 0.103 m/s
      stop: spacing 0.113 m, speed 0.060 m/s
      start: spacing 3.329 m, speed 0.395 m/s
      brake_2: spacing 0.654 m, speed 0.255 m/s
      brake_4: spacing 0.583 m, speed 0.276 m/s
      brake_6: spacing 0.504 m, speed 0.221 m/s
      step: spacing 0.580 m, speed 0.055 m/s
      settled gap at 5 m/s: profile 10.90 m, IDM 10.65 m (-2.3 %)
      settled gap at 10 m/s: profile 16.52 m, IDM 16.81 m (+1.8 %)
      settled gap at 20 m/s: profile 30.16 m, IDM 30.16 m (+0.0 %)
      settled gap at 30 m/s: profile 95.14 m, IDM 95.18 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="BMW_I3@ACC-S" carFollowModel="IDM" accel="2.0881" decel="1.5925" emergencyDecel="9.0000" tau="1.2296" minGap="4.5044" maxSpeed="30.6837" delta="6.2264" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.544 m, RMS speed 0.313 m/s over all;
      constant_5: spacing 1.612 m, speed 0.246 m/s
      constant_10: spacing 2.543 m, speed 0.261 m/s
      constant_20: spacing 2.511 m, speed 0.292 m/s
      constant_30: spacing 4.462 m, speed 0.369 m/s
      stop: spacing 0.642 m, speed 0.143 m/s
      start: spacing 3.378 m, speed 0.470 m/s
      brake_2: spacing 1.298 m, speed 0.396 m/s
      brake_4: spacing 1.029 m, speed 0.410 m/s
      brake_6: spacing 1.085 m, speed 0.418 m/s
      step: spacing 0.385 m, speed 0.092 m/s
      settled gap at 5 m/s: profile 16.86 m, IDM 16.64 m (-1.3 %)
      settled gap at 10 m/s: profile 27.91 m, IDM 27.64 m (-1.0 %)
      settled gap at 20 m/s: profile 55.06 m, IDM 55.08 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="1.3509" decel="0.9230" emergencyDecel="9.0000" tau="2.1580" minGap="5.8438" maxSpeed="30.3927" delta="3.7426" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261224114008-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.653 m, RMS speed 0.226 m/s over all;
      constant_5: spacing 0.715 m, speed 0.126 m/s
      constant_10: spacing 0.897 m, speed 0.091 m/s
      constant_20: spacing 0.841 m, speed 0.092 m/s
      constant_30: spacing 1.686 m, speed 0.189 m/s
      stop: spacing 0.170 m, speed 0.078 m/s
      start: spacing 5.206 m, speed 0.605 m/s
      brake_2: spacing 0.995 m, speed 0.346 m/s
      brake_4: spacing 0.578 m, speed 0.280 m/s
      brake_6: spacing 0.476 m, speed 0.247 m/s
      step: spacing 0.552 m, speed 0.079 m/s
      settled gap at 5 m/s: profile 12.71 m, IDM 12.49 m (-1.7 %)
      settled gap at 10 m/s: profile 19.92 m, IDM 20.05 m (+0.7 %)
      settled gap at 20 m/s: profile 37.50 m, IDM 37.50 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="1.7096" decel="1.3104" emergencyDecel="9.0000" tau="1.5036" minGap="4.9727" maxSpeed="30.7779" delta="4.7922" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
