MODULE CellEgm
    ! The cell's EGM position guidance (IRC5 RobotWare 6 with option 689-1 Externally Guided
    ! Motion; OmniCore RobotWare 7 alike). Load it into T_ROB1 and run main.
    !
    ! The robot follows the cell's EGM driver: every 4 ms it sends EgmRobot to the UDP
    ! device "CellSensor" (SIO.cfg, CellEgm_SIO.cfg here) and takes back EgmSensor, the
    ! planned pose of tool0's frame (the flange) in the base frame (wobj0). The guards
    ! below are the driver's too: egm.toml must say the same (docs/drivers.md).
    !
    !   \CommTimeout        1 s       the sensor silent this long stops EGM with an error
    !   \SampleRate         4 ms      the EGM cycle
    !   \MaxSpeedDeviation  20 deg/s  no axis is guided faster than this
    !   egm_conv_mm / _deg  converged within 0.02 mm and 0.01 degrees of the sensor's pose
    !   \CondTime           2 s       converged this long, EGMRunPose ends; the loop restarts it
    !
    ! The payload: set the tool's loaddata below (tool0 carries the end effector's mass).
    PERS tooldata cell_tool := [TRUE, [[0, 0, 0], [1, 0, 0, 0]], [6, [0, 0, 120], [1, 0, 0, 0], 0, 0, 0]];
    VAR egmident egm_id;
    CONST egm_minmax egm_conv_mm := [-0.02, 0.02];
    CONST egm_minmax egm_conv_deg := [-0.01, 0.01];
    CONST pose egm_corr_frame := [[0, 0, 0], [1, 0, 0, 0]];
    CONST pose egm_sensor_frame := [[0, 0, 0], [1, 0, 0, 0]];

    PROC main()
        EGMReset egm_id;
        EGMGetId egm_id;
        EGMSetupUC ROB_1, egm_id, "default", "CellSensor" \Pose \CommTimeout:=1;
        WHILE TRUE DO
            EGMActPose egm_id \Tool:=tool0 \WObj:=wobj0, egm_corr_frame, EGM_FRAME_BASE,
                egm_sensor_frame, EGM_FRAME_BASE \x:=egm_conv_mm \y:=egm_conv_mm \z:=egm_conv_mm
                \rx:=egm_conv_deg \ry:=egm_conv_deg \rz:=egm_conv_deg \LpFilter:=0
                \SampleRate:=4 \MaxPosDeviation:=1000 \MaxSpeedDeviation:=20;
            EGMRunPose egm_id, EGM_STOP_HOLD \x \y \z \Rx \Ry \Rz \CondTime:=2 \RampInTime:=0.05
                \PosCorrGain:=1;
        ENDWHILE
    ERROR
        IF ERRNO = ERR_UDPUC_COMM THEN
            TPWrite "CellEgm: the cell's EGM driver fell silent (CommTimeout); restarting";
            EGMReset egm_id;
            RETRY;
        ENDIF
    ENDPROC
ENDMODULE
