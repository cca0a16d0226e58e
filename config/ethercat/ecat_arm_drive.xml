<?xml version="1.0" encoding="UTF-8"?>
<!-- ESI (EtherCAT slave information, ETG.2000) of the emulated ecat_arm joint drive: a CiA 402
     torque-controlled drive behind one ESC. The SII EEPROM image is generated from this file
     (ecat_arm_core.sii), not stored in it. -->
<EtherCATInfo Version="1.6">
  <Vendor>
    <!-- Not an ETG-assigned vendor id: a value of our own for an emulated device, never to be
         used on a real network. -->
    <Id>#xECA70000</Id>
    <Name>ecat_arm</Name>
  </Vendor>
  <Descriptions>
    <Groups>
      <Group>
        <Type>ecat_arm drives</Type>
        <Name>ecat_arm drives</Name>
      </Group>
    </Groups>
    <Devices>
      <Device Physics="YY">
        <Type ProductCode="#x00000402" RevisionNo="#x00010000">ECAT-ARM-JD</Type>
        <Name>ecat_arm joint drive</Name>
        <GroupType>ecat_arm drives</GroupType>
        <Profile>
          <ProfileNo>402</ProfileNo>
        </Profile>
        <Fmmu>Outputs</Fmmu>
        <Fmmu>Inputs</Fmmu>
        <Fmmu>MBoxState</Fmmu>
        <Sm DefaultSize="128" StartAddress="#x1000" ControlByte="#x26" Enable="1">MBoxOut</Sm>
        <Sm DefaultSize="128" StartAddress="#x1080" ControlByte="#x22" Enable="1">MBoxIn</Sm>
        <!-- Process data: the SM2 watchdog is on (control bit 6). -->
        <Sm StartAddress="#x1100" ControlByte="#x64" Enable="1">Outputs</Sm>
        <Sm StartAddress="#x1180" ControlByte="#x20" Enable="1">Inputs</Sm>
        <RxPdo Fixed="1" Sm="2">
          <Index>#x1600</Index>
          <Name>RxPDO</Name>
          <Entry>
            <Index>#x6040</Index>
            <SubIndex>0</SubIndex>
            <BitLen>16</BitLen>
            <Name>Controlword</Name>
            <DataType>UINT</DataType>
          </Entry>
          <Entry>
            <Index>#x6060</Index>
            <SubIndex>0</SubIndex>
            <BitLen>8</BitLen>
            <Name>Modes of operation</Name>
            <DataType>SINT</DataType>
          </Entry>
          <Entry>
            <Index>#x6071</Index>
            <SubIndex>0</SubIndex>
            <BitLen>16</BitLen>
            <Name>Target torque</Name>
            <DataType>INT</DataType>
          </Entry>
        </RxPdo>
        <TxPdo Fixed="1" Sm="3">
          <Index>#x1A00</Index>
          <Name>TxPDO</Name>
          <Entry>
            <Index>#x6041</Index>
            <SubIndex>0</SubIndex>
            <BitLen>16</BitLen>
            <Name>Statusword</Name>
            <DataType>UINT</DataType>
          </Entry>
          <Entry>
            <Index>#x6061</Index>
            <SubIndex>0</SubIndex>
            <BitLen>8</BitLen>
            <Name>Modes of operation display</Name>
            <DataType>SINT</DataType>
          </Entry>
          <Entry>
            <Index>#x6064</Index>
            <SubIndex>0</SubIndex>
            <BitLen>32</BitLen>
            <Name>Position actual value</Name>
            <DataType>DINT</DataType>
          </Entry>
          <Entry>
            <Index>#x606C</Index>
            <SubIndex>0</SubIndex>
            <BitLen>32</BitLen>
            <Name>Velocity actual value</Name>
            <DataType>DINT</DataType>
          </Entry>
          <Entry>
            <Index>#x6077</Index>
            <SubIndex>0</SubIndex>
            <BitLen>16</BitLen>
            <Name>Torque actual value</Name>
            <DataType>INT</DataType>
          </Entry>
          <Entry>
            <Index>#x2010</Index>
            <SubIndex>0</SubIndex>
            <BitLen>32</BitLen>
            <Name>Joint torque sensor</Name>
            <DataType>DINT</DataType>
          </Entry>
          <Entry>
            <Index>#x603F</Index>
            <SubIndex>0</SubIndex>
            <BitLen>16</BitLen>
            <Name>Error code</Name>
            <DataType>UINT</DataType>
          </Entry>
        </TxPdo>
        <Mailbox>
          <CoE SdoInfo="false" PdoAssign="true" PdoConfig="false" PdoUpload="false"
               CompleteAccess="true"/>
        </Mailbox>
        <Dc>
          <OpMode>
            <Name>DC</Name>
            <Desc>DC synchronous (SYNC0)</Desc>
            <AssignActivate>#x0300</AssignActivate>
            <CycleTimeSync0 Factor="1">1000000</CycleTimeSync0>
            <ShiftTimeSync0>0</ShiftTimeSync0>
          </OpMode>
          <OpMode>
            <Name>Free run</Name>
            <Desc>Free run (no DC)</Desc>
            <AssignActivate>#x0000</AssignActivate>
          </OpMode>
        </Dc>
        <Eeprom>
          <ByteSize>2048</ByteSize>
          <!-- ESC configuration area, words 0-3: PDI control 0x05 (SPI) with ESC
               configuration 0x0C (DC SYNC out and latch in units on), PDI configuration 0,
               SYNC impulse 1000 x 10 ns, extended PDI configuration 0. -->
          <ConfigData>050C0000E8030000</ConfigData>
        </Eeprom>
      </Device>
    </Devices>
  </Descriptions>
</EtherCATInfo>
