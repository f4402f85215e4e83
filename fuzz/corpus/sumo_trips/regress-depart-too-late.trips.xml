<?xml version="1.0" encoding="UTF-8"?>
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocn="http://sumo.dlr.de/psd/rqutes_file.xsd">
    <vType id="car" accel="2.6"/>
    <trip id="0" depart="5.00" fromJunction="r0c0" toJunction="r1c2"/>
    <trip id="1" depart="4.00" fromJunction="r1c1" toJunction="r0c0"/>
    <trip id="2" depart="24444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444444.00" fromJunction="r0c2" toJunction="r0c0"/>
</routes>
