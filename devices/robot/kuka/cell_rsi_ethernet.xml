<ROOT>
   <!-- The cell's RSI Ethernet configuration (KR C4, RSI 3.x / 4.x).
        Copy to C:\KRC\ROBOTER\Config\User\Common\SensorInterface\ on the controller.
        The cell's RSI driver reads this very file (devices/robot/rsi_config.py). -->
   <CONFIG>
      <IP_NUMBER>192.168.1.10</IP_NUMBER>   <!-- the cell PC's address on the RSI network -->
      <PORT>49152</PORT>                    <!-- the port the driver listens on -->
      <SENTYPE>CellSensor</SENTYPE>         <!-- the driver answers <Sen Type="CellSensor"> -->
      <ONLYSEND>FALSE</ONLYSEND>
   </CONFIG>
   <SEND>
      <ELEMENTS>
         <ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_RSol" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_ASPos" TYPE="DOUBLE" INDX="INTERNAL" />
         <ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />
      </ELEMENTS>
   </SEND>
   <RECEIVE>
      <ELEMENTS>
         <!-- Increments (RSI_ON(#RELATIVE)): HOLDON 0, so a late answer adds nothing. -->
         <ELEMENT TAG="RKorr.X" TYPE="DOUBLE" INDX="1" HOLDON="0" />
         <ELEMENT TAG="RKorr.Y" TYPE="DOUBLE" INDX="2" HOLDON="0" />
         <ELEMENT TAG="RKorr.Z" TYPE="DOUBLE" INDX="3" HOLDON="0" />
         <ELEMENT TAG="RKorr.A" TYPE="DOUBLE" INDX="4" HOLDON="0" />
         <ELEMENT TAG="RKorr.B" TYPE="DOUBLE" INDX="5" HOLDON="0" />
         <ELEMENT TAG="RKorr.C" TYPE="DOUBLE" INDX="6" HOLDON="0" />
         <!-- 1 ends RSI_MOVECORR through the context's STOP object (the driver closing). -->
         <ELEMENT TAG="Stop" TYPE="BOOL" INDX="7" HOLDON="1" />
      </ELEMENTS>
   </RECEIVE>
</ROOT>
